"""The paper's figures (Section IV, Figs. 3-10), the benchmark comparison and sweep figures.

Everything here is drawn from what a run saved (``metrics.csv``, the evaluation's
``episode.mcap`` through :mod:`uavsec.export`, ``summary.json``, ``clusters.json``),
never from in-memory training state. Figure functions take plain data (pandas
DataFrames / dicts) and return a :class:`~uavsec.plots.style.Drawn` (the matplotlib
``Figure`` and the files written); :mod:`uavsec.plots.runs` finds and loads runs.

Modules: ``style`` (IEEE sizes, saving), ``training`` (Figs. 3-6, 10c), ``episode``
(Figs. 7-9, 10a, 10b, 10), ``bench`` (benchmark bars + table), ``sweep`` (metric vs
grid parameter), ``layout`` (the clustering figure of ``uavsec cluster``), ``runs``.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..errors import UavsecError

if TYPE_CHECKING:  # pragma: no cover
    from .runs import RunSet

TRAINING_FIGS = ("fig3", "fig4", "fig5", "fig6", "fig10c")
EPISODE_FIGS = ("fig7", "fig8", "fig9", "fig10a", "fig10b")
FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig10a", "fig10b", "fig10c",
           "bench", "sweep")
ALL = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "bench")
ALL_SCHEMES = ("sctpd", "ben1", "ben2")


def expand(names: Sequence[str], is_sweep: bool) -> list[str]:
    """'all' -> the paper's figures + bench (+ sweep on a sweep folder); order kept, duplicates dropped."""
    out: list[str] = []
    for n in names:
        out += (list(ALL) + (["sweep"] if is_sweep else [])) if n == "all" else [n]
    return list(dict.fromkeys(out))


def compared_schemes(runset: "RunSet") -> list[str]:
    """Schemes of the comparison figures (3, 4, 10c, bench): all three from a runs folder (a missing
    one is an error naming the command that makes it); from a sweep, the schemes it holds."""
    if runset.is_sweep and runset.schemes():
        return runset.schemes()
    return list(ALL_SCHEMES)


def _needs(name: str, scheme: str, compared: list[str]) -> tuple[list[str], bool]:
    """(schemes whose runs the figure needs, whether it needs the evaluation of ``scheme``)."""
    if name in ("fig3", "fig4", "fig10c", "bench"):
        return compared, False
    if name == "fig10":
        return compared + [scheme], True
    if name in ("fig5", "fig6"):
        return [scheme], False
    if name in EPISODE_FIGS:
        return [scheme], True
    return [], False


def make_figures(names: Sequence[str], runset: "RunSet", out_dir: str | Path, *,
                 formats: Sequence[str] = ("png", "pdf"), window: int = 20, scheme: str = "sctpd") -> list[Path]:
    """Draw the named figures (see :data:`FIGURES`, or 'all') from ``runset`` into ``out_dir``.

    Per-slot figures (7-9, 10a, 10b) use the evaluation of ``scheme``'s first run. Everything a
    figure needs is checked before anything is drawn, so a missing run fails with one line and
    no partial output. Returns the paths written.
    """
    names = expand(names, runset.is_sweep)
    bad = [n for n in names if n not in FIGURES]
    if bad:
        raise UavsecError(f"unknown figure {bad[0]!r}: choose from {', '.join(FIGURES)}, all")
    if "sweep" in names and not runset.is_sweep:
        raise UavsecError(f"plot sweep: {runset.source} has no sweep.json; pass the sweep folder with --runs-dir")
    compared = compared_schemes(runset)
    for n in names:
        need, need_eval = _needs(n, scheme, compared)
        for s in need:
            runset.require(s)
        if need_eval:
            runset.require(scheme)[0].require_eval()  # the "run `uavsec eval`" line when missing
        if n == "bench":
            for s in need:
                for r in runset.require(s):
                    r.require_eval(summary=True)

    from . import bench as bench_mod
    from . import episode, training
    from .runs import sweep_frame
    from .sweep import sweep_figures
    from ..energy import PropulsionModel

    out = Path(out_dir)
    paths: list[Path] = []
    kw = {"formats": formats}
    tables: dict | None = None

    def episode_tables() -> dict:
        nonlocal tables
        if tables is None:
            tables = runset.require(scheme)[0].episode_tables()
        return tables

    for n in names:
        base = out / n
        if n == "fig3":
            d = training.fig3(runset.metrics(compared), base, window=window, **kw)
        elif n == "fig4":
            vmin = PropulsionModel.from_config(runset.require(compared[0])[0].config.scenario).v_min_power
            d = training.fig4(runset.metrics(compared), base, window=window, v_min_power=vmin, **kw)
        elif n in ("fig5", "fig6"):
            fn = training.fig5 if n == "fig5" else training.fig6
            d = fn(runset.metrics([scheme])[scheme], base, window=window, **kw)
        elif n == "fig10c":
            d = training.fig10c(runset.metrics(compared), base, window=window, **kw)
        elif n == "fig7":
            d = episode.fig7(episode_tables()["uav_slots"], base, **kw)
        elif n == "fig8":
            t = episode_tables()
            d = episode.fig8(t["uav_slots"], t["user_slots"], base, **kw)
        elif n == "fig9":
            k_f = runset.require(scheme)[0].config.scenario.k_f
            d = episode.fig9(episode_tables()["uav_slots"], base, k_f=k_f, **kw)
        elif n == "fig10a":
            run = runset.require(scheme)[0]
            d = episode.fig10a(episode_tables()["uav_slots"], run.scenario(), base,
                               area=run.config.scenario.area_size, **kw)
        elif n == "fig10b":
            d = episode.fig10b(episode_tables()["uav_slots"], base, **kw)
        elif n == "fig10":
            run = runset.require(scheme)[0]
            d = episode.fig10(episode_tables()["uav_slots"], run.scenario(), runset.metrics(compared), base,
                              window=window, area=run.config.scenario.area_size, **kw)
        elif n == "bench":
            summ = {s: [r.summary() for r in runset.require(s)] for s in compared}
            d = bench_mod.bench(summ, out, **kw)
        else:  # sweep
            paths += [p for dr in sweep_figures(sweep_frame(runset.trials or []), out, **kw) for p in dr.paths]
            continue
        paths += d.paths
    return paths


def plot_all(runs: "dict[str, str | Path]", out_dir: str | Path, *, formats: Sequence[str] = ("png", "pdf"),
             window: int = 20, scheme: str = "sctpd") -> list[Path]:
    """Every figure of ``uavsec plot all`` from explicit run folders ``{scheme: RUN_DIR}`` (as
    ``uavsec reproduce`` has them); returns the paths written."""
    from .runs import RunSet

    paths = {s: [Path(p)] for s, p in runs.items()}
    source = Path(next(iter(runs.values()))).parent if runs else Path("runs")
    return make_figures(["all"], RunSet(source, paths), out_dir, formats=formats, window=window, scheme=scheme)
