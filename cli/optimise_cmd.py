"""`uavsec optimise`: an open-loop reference plan optimised on the environment itself."""
from __future__ import annotations

import click

from uavsec.config import SCHEMES

from .common import config_options, echo_path, resolve_config


@click.command("optimise")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for plan.csv, optimise.json and the evaluation of the plan (episode.mcap, summary.json).")
@click.option("--scheme", type=click.Choice(SCHEMES), default=None,
              help="Scheme whose scenario and scheduling the plan is for (default: the config's, sctpd).")
@click.option("--seed", type=int, default=None, help="Seed of the clustering and of the search (default: the config's, 0).")
@click.option("--budget", type=click.Choice(["quick", "default", "long"]), default="default", show_default=True,
              help="Search budget: quick (under 2 minutes), default (a few minutes), long (about 3x default).")
@config_options
@click.option("--force", is_flag=True, help="Replace an earlier optimisation in --out.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def command(out_dir: str, scheme: str | None, seed: int | None, budget: str, config_path: str | None,
            overrides: tuple[str, ...], force: bool, quiet: bool) -> None:
    """Optimise speed, heading and power of every UAV over the whole episode with full knowledge
    of the model (E's path, the users, the deterministic physics), keeping every constraint.

    Cross-entropy search over station schedules flown by a constraint-keeping controller, then
    per-slot power descent, all on the environment itself (docs/optimise.md). The plan is
    written as plan.csv, flown with `uavsec eval --plan` semantics into episode.mcap and
    summary.json, and compared with the scripted nearest-user tours in optimise.json.

    \b
    Examples:
      uavsec optimise --out runs/optimised
      uavsec optimise --out runs/opt-ben2 --scheme ben2 --budget quick
      uavsec eval --plan runs/optimised/plan.csv --out runs/opt-replay   # the same episode again
    """
    from uavsec.optimise.run import check_out, optimise_run

    cfg = resolve_config(config_path, overrides, scheme=scheme, seed=seed)
    check_out(out_dir, force)
    rep = optimise_run(cfg, out_dir, budget=budget, force=force, progress=not quiet)
    for name in ("plan.csv", "optimise.json", "episode.mcap", "summary.json"):
        echo_path(name.split(".")[0], f"{out_dir.rstrip('/')}/{name}")
    refs = ", ".join(f"{k} {v:.1f} (margin {rep['margin_mbit'][k]:+.1f})" for k, v in rep["references_fst_mbit"].items())
    click.echo(f"FST {rep['fst_mbit']:.1f} Mbit in {rep['slots']} slots, violations {rep['violations']}, "
               f"all home: {'yes' if rep['all_home'] else 'no'}; {rep['rollouts']} rollouts, {rep['seconds']:.0f} s\n"
               f"scripted tours: {refs}")
