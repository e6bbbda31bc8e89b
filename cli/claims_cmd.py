"""`uavsec claims`: the paper's eight Section IV claims recomputed from saved runs."""
from __future__ import annotations

import click

from uavsec.config import SCHEMES
from uavsec.errors import UavsecError

from .common import FORCE_OUT_HELP, echo_path, parse_runs, write_out_file


@click.command("claims")
@click.option("--runs-dir", default="runs", show_default=True, type=click.Path(file_okay=False),
              help="Where to find runs: a runs folder (<dir>/<scheme>*/), a sweep folder (sweep.json) or figures/data.")
@click.option("--run", "run_items", multiple=True, metavar="SCHEME=DIR",
              help="Use this run folder for SCHEME (repeatable), e.g. --run ben2=runs/ben2_long.")
@click.option("--scheme", default="sctpd", show_default=True, type=click.Choice(SCHEMES),
              help="Scheme on which claims 4-8 (speed, violations, losses, arrival) are judged.")
@click.option("--out", "out_file", default=None, type=click.Path(dir_okay=False),
              help="Also write the table to this Markdown file (atomically).")
@click.option("--critic-fit", is_flag=True,
              help="Claim 7 with a scale: for each --scheme run with a checkpoint.pt, the final critics' loss over "
                   "the whole replay buffer against the variance of their TD targets, below the claims (and in "
                   "--out); seconds per run.")
@click.option("--force", is_flag=True, help=FORCE_OUT_HELP)
def command(runs_dir: str, run_items: tuple[str, ...], scheme: str, out_file: str | None, critic_fit: bool,
            force: bool) -> None:
    """Print the claims table: held / not held, with the measured numbers.

    Claims are judged on the training metrics (metrics.csv) of every scheme's
    runs; several seeds are averaged episode by episode (the comparisons, claims
    1-3, over the seeds every scheme has), and a last column says, of the seeds
    each claim can be checked on, on how many it holds alone. Criteria:
    `uavsec.stages.claims` docstring and docs/reproduction.md.

    \b
    Examples:
      uavsec claims                               # runs/<scheme>/
      uavsec claims --runs-dir figures/paper5/data   # the committed 5-seed reproduction
      uavsec claims --runs-dir runs/sweep --out claims.md
      uavsec claims --runs-dir runs/sweep --critic-fit   # + how well the critics fit (runs with checkpoints)
    """
    from uavsec.stages.claims import claims_report
    from uavsec.runfiles.discovery import find_runs

    runset = find_runs(runs_dir, explicit=parse_runs(run_items))
    if not runset.schemes():
        raise UavsecError(f"no runs in {runs_dir}: train some with `uavsec train --scheme S` or `uavsec reproduce`")
    table = claims_report(runset.metrics_by_seed(runset.schemes()), scheme)
    if critic_fit:   # before anything is written: a run without a checkpoint leaves no half-written file
        table += "\n" + _critic_fit_table([p for p in runset.paths.get(scheme, []) if (p / "checkpoint.pt").is_file()],
                                           scheme)
    if out_file:
        write_out_file(out_file, table, force)  # first, so a bad --out prints nothing but its error
    if runset.note:
        click.echo(f"note: {runset.note}", err=True)
    click.echo(table, nl=False)
    if out_file:
        echo_path("table", out_file)


def _critic_fit_table(runs: list, scheme: str) -> str:
    from uavsec.stages.critic_fit import NO_CHECKPOINT_HINT, critic_fit_table, run_critic_fit

    if not runs:
        raise UavsecError(f"--critic-fit: no {scheme} run here has a checkpoint.pt ({NO_CHECKPOINT_HINT})")
    from tqdm.auto import tqdm

    fits = {}
    for p in tqdm(runs, desc="critic fit", unit="run", disable=None, leave=False):   # a bar on a terminal only
        fits[p.name] = run_critic_fit(p)
    return critic_fit_table(fits)
