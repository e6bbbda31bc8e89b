"""`uavsec train`: train SCTPD or a benchmark with MADDPG."""
from __future__ import annotations

import click

from uavsec.train import PROFILES, apply_profile, default_run_dir, train

from .common import config_options, echo_path, resolve_config

SCHEME = click.Choice(["sctpd", "ben1", "ben2"])


@click.command("train")
@click.option("--scheme", "--bench", "scheme", type=SCHEME, default=None,
              help="sctpd (fair scheduling + jammer), ben1 (max-rate scheduling, reward on total secrecy "
                   "throughput), ben2 (fair scheduling, no jammer). Default: the config's scheme (sctpd).")
@click.option("--episodes", type=int, default=None, help="Training episodes (overrides the profile).")
@click.option("--seed", type=int, default=None, help="Seed of clustering, networks, noise and replay (default 0).")
@click.option("--profile", type=click.Choice(list(PROFILES)), default=None,
              help=f"quick = {PROFILES['quick']['episodes']} episodes (minutes), paper = 1000 episodes (hours). "
                   "Default: the config's train.episodes (1000).")
@config_options
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Run directory (default runs/<scheme>/, where eval and plot look).")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint.")
@click.option("--force", is_flag=True, help="Replace an existing run in --out.")
@click.option("--device", default=None, help="cpu (default) or cuda.")
@click.option("--threads", type=int, default=None, help="torch threads (0 = all cores).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def command(scheme: str | None, episodes: int | None, seed: int | None, profile: str | None, config_path: str | None,
            overrides: tuple[str, ...], out_dir: str | None, resume: bool, force: bool, device: str | None,
            threads: int | None, quiet: bool) -> None:
    """Train the agents of one scheme (MADDPG with dimension expansion, paper hyper-parameters).

    Writes RUN/config.toml, clusters.json, metrics.csv (one row per episode),
    checkpoint.pt (every train.checkpoint_every episodes and at the end) and
    policy.pt. Ctrl-C finishes the current episode, checkpoints and stops;
    `--resume` continues to the same result as an uninterrupted run.
    """
    extra = [f"train.device=\"{device}\""] if device else []
    extra += [f"train.threads={threads}"] if threads is not None else []
    cfg = resolve_config(config_path, overrides + tuple(extra), scheme=scheme, seed=seed)
    apply_profile(cfg, profile)
    if episodes is not None:
        cfg.train.episodes = episodes
        from uavsec.config import validate

        validate(cfg)
    run = train(cfg, out_dir or default_run_dir(cfg.scheme), resume=resume, force=force, progress=not quiet)
    echo_path("run", run)
    echo_path("metrics", run / "metrics.csv")
    if not (run / "policy.pt").exists():  # stopped by Ctrl-C after a checkpoint
        click.echo(f"stopped early; continue with `uavsec train --resume --scheme {cfg.scheme} --out {run}`", err=True)
        raise SystemExit(130)
