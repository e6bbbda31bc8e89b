"""`uavsec sweep`: many schemes x seeds x grid points, on a local process pool or on Ray."""
from __future__ import annotations

import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path

import click

from uavsec.errors import UavsecError
from uavsec.config import toml_value

from .common import config_options, echo_path, precision_option, profile_option


@click.command("sweep")
@click.option("--schemes", default=None, metavar="LIST", help="Comma list of sctpd, ben1, ben2 [default: all three].")
@click.option("--seeds", default=None, metavar="SEEDS", help="Seeds: a range 0-4, a list 0,2,5, or both 0-2,7 [default: 0].")
@click.option("--grid", "grid", multiple=True, metavar="KEY=V1,V2,...",
              help="Scan one config field, e.g. --grid scenario.jammer_max_power=0.1,0.3,0.5 (repeatable: "
                   "the cartesian product; values read as TOML).")
@profile_option()
@click.option("--episodes", type=int, default=None, help="Training episodes per trial (overrides the profile).")
@config_options
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: a process pool on this machine; ray: Ray tasks (pip install 'uavsec[ray]').")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Trials at once [default: CPU count; with --address, the cluster's CPUs].")
@click.option("--address", default=None, help="Ray cluster to join (e.g. auto or 10.0.0.1:6379); default: a local Ray.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/sweep", show_default=True,
              help="Sweep directory: one run folder per trial + sweep.json, summary.csv, aggregate.csv.")
@click.option("--force", is_flag=True, help="Start the sweep in --out over (deletes its trials).")
@click.option("--summary", "summary_dir", type=click.Path(file_okay=False), default=None, metavar="SWEEP_DIR",
              help="Only (re)write SWEEP_DIR/summary.csv and aggregate.csv and print them: per trial the last 10% "
                   "of training (FST, the lowest D's arrival rate, the most saturated agent), the eval FST, the "
                   "pace of the running trials, and the time the sweep has left at that pace.")
@click.option("--collect", "collect_dir", type=click.Path(file_okay=False), default=None, metavar="DEST",
              help="Only copy the done trials of --out, small files only (no checkpoint.pt), into DEST, a "
                   "sweep folder of its own to commit while the sweep runs on; repeat as trials finish.")
@precision_option
@click.option("--quiet", is_flag=True, help="No live progress line.")
def command(schemes: str | None, seeds: str | None, grid: tuple[str, ...], profile: str | None,
            episodes: int | None, config_path: str | None, overrides: tuple[str, ...], backend: str,
            workers: int | None, address: str | None, out_dir: str, force: bool, summary_dir: str | None,
            collect_dir: str | None, precision: str | None, quiet: bool) -> None:
    """Train and evaluate every scheme x seed x grid point, each in SWEEP/<trial>/ like `uavsec train`.

    \b
      uavsec sweep --schemes sctpd,ben2 --seeds 0-2 --profile quick --out runs/sweep
      uavsec sweep --grid scenario.jammer_max_power=0.1,0.3,0.5 --seeds 0-4 --out runs/pj
      uavsec sweep --backend ray --address auto ... # trials as Ray tasks on a cluster
      uavsec sweep --summary runs/sweep             # summary.csv + aggregate.csv only
      uavsec sweep --out runs/sweep --collect results/sweep   # done trials' small files, to commit
      uavsec plot all --runs-dir runs/sweep         # figures: mean and 95% band over seeds

    Re-running the same command skips done trials, resumes interrupted ones from
    their checkpoints and retries failed ones; `uavsec sweep --out DIR` alone
    continues the sweep stored in DIR; the same command with more seeds or
    schemes extends it. Ctrl-C, or SIGTERM to the sweep (`kill PID`, also for
    one started in the background): running trials checkpoint after their
    current episode and stop.
    """
    from uavsec import sweep as sw
    from uavsec.sweep.runner import sweep_spec

    if summary_dir is not None:
        _print_summary(sw, Path(summary_dir))
        return
    if collect_dir is not None:
        from uavsec.sweep.collect import collect_results
        copied = collect_results(out_dir, collect_dir)
        click.echo(f"collected {len(copied)} done trial(s): {', '.join(copied) or '-'}", err=True)
        _print_summary(sw, Path(collect_dir))
        return
    out = Path(out_dir)
    overrides += (f"train.precision={toml_value(precision)}",) if precision else ()
    spec = sweep_spec(out, schemes=schemes, seeds=seeds, grid=grid, overrides=overrides, config_path=config_path,
                      profile=profile, episodes=episodes, force=force)
    n = len(spec.trials())
    click.echo(f"sweep of {n} trial(s) into {out} ({backend} backend)", err=True)
    result = sw.run_sweep(spec, out, backend=backend, workers=workers, address=address, force=force,
                          progress=not quiet, command="uavsec " + shlex.join(sys.argv[1:]))
    click.echo(sw.trial_table(result.trials))
    _, agg = sw.summarize(out)
    click.echo("")
    click.echo(sw.aggregate_table(agg, [a.key for a in spec.grid]))
    echo_path("sweep", out / sw.SWEEP_FILE)
    echo_path("summary", out / "summary.csv")
    echo_path("aggregate", out / "aggregate.csv")
    if result.interrupted:
        click.echo(f"interrupted: {result.count('done')}/{n} trials done; re-run the same command to resume", err=True)
        sys.exit(130)
    failed = result.count("failed")
    if failed:
        raise UavsecError(f"{failed} of {n} trial(s) failed (errors above); re-run the same command to retry them")


def _print_summary(sw, sweep_dir: Path) -> None:  # noqa: ANN001 (module)
    rows, agg = sw.summarize(sweep_dir)
    grid_keys = [g["key"] for g in sw.read_sweep_file(sweep_dir).get("spec", {}).get("grid", [])]
    done = sum(r["status"] == "done" for r in rows)
    now = datetime.now(timezone.utc)
    click.echo(sw.progress_table(rows, now))
    left = sw.time_left(rows, now)
    click.echo(f"\n{done} of {len(rows)} trial(s) done" + (f"; {left}" if left else ""))
    click.echo(sw.aggregate_table(agg, grid_keys))
    echo_path("summary", sweep_dir / "summary.csv")
    echo_path("aggregate", sweep_dir / "aggregate.csv")
