"""`uavsec plot`: the paper's figures (3-10), the benchmark comparison and sweep figures from saved runs."""
from __future__ import annotations

import click

from uavsec.config import SCHEMES

from .common import parse_runs

NAMES = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig10a", "fig10b", "fig10c", "saturation",
         "arrival", "bench", "sweep", "jamgain", "all")



@click.command("plot")
@click.argument("names", nargs=-1, required=True, type=click.Choice(NAMES), metavar="NAME...")
@click.option("--runs-dir", default="runs", show_default=True, type=click.Path(file_okay=False),
              help="Where to find runs: a runs folder (<dir>/<scheme>*/), a sweep folder (sweep.json) or figures/data.")
@click.option("--run", "run_items", multiple=True, metavar="SCHEME=DIR",
              help="Use this run folder for SCHEME (repeatable), e.g. --run ben2=runs/ben2_long.")
@click.option("--out", "out_dir", default=None, type=click.Path(file_okay=False),
              help="Folder the figures (and bench.csv/bench.md) are written to. Default: <runs-dir>/figures, "
                   "beside the runs they are drawn from; the committed figures/ only with --out figures.")
@click.option("--format", "fmt", default="png,pdf", show_default=True, help="Comma-separated: png, pdf, svg.")
@click.option("--window", default=20, show_default=True, type=click.IntRange(min=1),
              help="Moving-average window (episodes) of the training curves.")
@click.option("--scheme", default="sctpd", show_default=True, type=click.Choice(SCHEMES),
              help="Scheme whose losses/violations/saturation/arrival (Figs. 5, 6, saturation, arrival) and evaluation "
                   "episode (Figs. 7-10b) are drawn.")
@click.option("--episode", "episode_dir", default=None, type=click.Path(file_okay=False),
              help="jamgain: run or evaluation folder whose episode is mapped (default: --scheme's run).")
@click.option("--slot", type=click.IntRange(min=1), default=None,
              help="jamgain: slot of the map (default: where the best J would add the most).")
def command(names: tuple[str, ...], runs_dir: str, run_items: tuple[str, ...], out_dir: str, fmt: str,
            window: int, scheme: str, episode_dir: str | None, slot: int | None) -> None:
    """Draw figures from saved runs (never from memory) into --out (default <runs-dir>/figures).

    \b
    NAME: fig3 (reward, secrecy throughput, fairness per episode), fig4 (average speed),
    fig5 (actor/critic loss), fig6 (constraint violations), saturation (fraction of saturated actor
    outputs per agent: a collapse at a glance), arrival (fraction of episodes each agent ends at
    its end point, with claim 8's 0.9 bar), fig7 (speed over the flight),
    fig8 (scheduling, secrecy rate), fig9 (cluster fairness), fig10 (trajectories, power, FST;
    also fig10a/b/c alone), bench (bars + bench.csv + bench.md), sweep (metrics vs each grid
    parameter; needs a sweep folder), jamgain (J's best-case gain map of one slot and per slot;
    --episode, --slot), all.

    \b
    Examples:
      uavsec plot all                              # latest run of each scheme under runs/ -> runs/figures/
      uavsec plot all --runs-dir figures/paper5/data --out figures/paper5   # redraw the 5-seed reproduction
      uavsec plot fig3 sweep --runs-dir runs/sweep # mean and 95% band across seeds
      uavsec plot fig10 --run sctpd=runs/sctpd_2 --format pdf
    """
    from uavsec.plots import make_figures
    from uavsec.runfiles.runs import find_runs
    from uavsec.plots.style import parse_formats

    formats = parse_formats(fmt)
    out = out_dir if out_dir is not None else f"{runs_dir}/figures"
    paths, runset = [], None
    if "jamgain" in names:
        from uavsec.plots.jamgain import jamgain

        episode = episode_dir or parse_runs(run_items).get(scheme) or f"{runs_dir}/{scheme}"
        paths += jamgain(episode, out, slot, formats=formats)
        names = tuple(n for n in names if n != "jamgain")
    if names:
        runset = find_runs(runs_dir, explicit=parse_runs(run_items))
        paths += make_figures(names, runset, out, formats=formats, window=window, scheme=scheme)
    if runset is not None and runset.note:
        click.echo(f"note: {runset.note}", err=True)
    for p in paths:
        click.echo(str(p))
