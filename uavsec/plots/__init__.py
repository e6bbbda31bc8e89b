"""The paper's figures (Section IV, Figs. 3-10), the benchmark comparison and sweep figures.

Everything here is drawn from what a run saved (``metrics.csv``, the evaluation's
``episode.mcap`` through :mod:`uavsec.runfiles.export`, ``summary.json``, ``clusters.json``),
never from in-memory training state. Figure functions take plain data (pandas
DataFrames / dicts) and return a :class:`~uavsec.plots.style.Drawn` (the matplotlib
``Figure`` and the files written); :mod:`uavsec.runfiles.runs` finds and loads runs.

Modules: ``style`` (IEEE sizes, saving), ``training`` (Figs. 3-6, 10c), ``episode``
(Figs. 7-9, 10a, 10b, 10), ``bench`` (benchmark bars + table), ``sweep`` (metric vs
grid parameter), ``layout`` (the clustering figure of ``uavsec cluster``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

from ..model.energy import PropulsionModel
from ..config import SCHEMES
from ..errors import UavsecError
from ..runfiles.runs import RunSet, sweep_frame
from . import bench as bench_mod
from . import episode, training
from .sweep import sweep_figures

# training figures of one scheme's agents
AGENT_TRAINING_FIGS = {"fig5": training.fig5, "fig6": training.fig6, "saturation": training.saturation,
                       "arrival": training.arrival}
EPISODE_FIGS = ("fig7", "fig8", "fig9", "fig10a", "fig10b")
FIGURES = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig10a", "fig10b", "fig10c",
           "saturation", "arrival", "bench", "sweep")
ALL = ("fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "saturation", "arrival", "bench")
ALL_SCHEMES = SCHEMES


def expand(names: Sequence[str], is_sweep: bool) -> list[str]:
    """'all' -> the paper's figures + bench (+ sweep on a sweep folder); order kept, duplicates dropped."""
    out: list[str] = []
    for n in names:
        out += (list(ALL) + (["sweep"] if is_sweep else [])) if n == "all" else [n]
    return list(dict.fromkeys(out))


def compared_schemes(runset: RunSet) -> list[str]:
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
    if name in AGENT_TRAINING_FIGS:
        return [scheme], False
    if name in EPISODE_FIGS:
        return [scheme], True
    return [], False


def _check_inputs(names: Sequence[str], runset: RunSet, scheme: str, compared: list[str]) -> None:
    """Everything the figures need, before anything is drawn: one line naming the missing run."""
    if "sweep" in names and not runset.is_sweep:
        raise UavsecError(f"plot sweep: {runset.source} has no sweep.json; pass the sweep folder with --runs-dir")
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


def _draw(n: str, runset: RunSet, out: Path, scheme: str, compared: list[str], window: int,
          formats: Sequence[str]) -> list[Path]:
    """Draw one figure into ``out``; returns the paths written."""
    base, kw, run = out / n, {"formats": formats}, runset.require(scheme)[0] if runset.has(scheme) else None
    if n in ("fig3", "fig10c"):
        fn = training.fig3 if n == "fig3" else training.fig10c
        return fn(runset.metrics(compared), base, window=window, **kw).paths
    if n == "fig4":
        vmin = PropulsionModel.from_config(runset.require(compared[0])[0].config.scenario).v_min_power
        return training.fig4(runset.metrics(compared), base, window=window, v_min_power=vmin, **kw).paths
    if n in AGENT_TRAINING_FIGS:
        return AGENT_TRAINING_FIGS[n](runset.metrics([scheme])[scheme], base, window=window, **kw).paths
    if n == "bench":
        return bench_mod.bench({s: [r.summary() for r in runset.require(s)] for s in compared}, out, **kw,
                               references=bench_mod.reference_summaries(runset.source)).paths
    if n == "sweep":
        return [p for dr in sweep_figures(sweep_frame(runset.trials or []), out, **kw) for p in dr.paths]
    layout, tables = run.episode()
    uav, area = tables["uav_slots"], run.config.scenario.area_size
    if n == "fig7":
        return episode.fig7(uav, base, **kw).paths
    if n == "fig8":
        return episode.fig8(uav, tables["user_slots"], base, **kw).paths
    if n == "fig9":
        return episode.fig9(uav, base, k_f=run.config.scenario.k_f, **kw).paths
    if n == "fig10a":
        return episode.fig10a(uav, layout, base, area=area, **kw).paths
    if n == "fig10b":
        return episode.fig10b(uav, base, **kw).paths
    return episode.fig10(uav, layout, runset.metrics(compared), base, window=window, area=area, **kw).paths


def make_figures(names: Sequence[str], runset: RunSet, out_dir: str | Path, *,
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
    compared = compared_schemes(runset)
    _check_inputs(names, runset, scheme, compared)
    paths: list[Path] = []
    for n in names:
        paths += _draw(n, runset, Path(out_dir), scheme, compared, window, formats)
    return paths


def plot_all(runs: "dict[str, str | Path]", out_dir: str | Path, *, formats: Sequence[str] = ("png", "pdf"),
             window: int = 20, scheme: str = "sctpd") -> list[Path]:
    """Every figure of ``uavsec plot all`` from explicit run folders ``{scheme: RUN_DIR}`` (as
    ``uavsec reproduce`` has them); returns the paths written."""
    paths = {s: [Path(p)] for s, p in runs.items()}
    source = Path(next(iter(runs.values()))).parent if runs else Path("runs")
    return make_figures(["all"], RunSet(source, paths), out_dir, formats=formats, window=window, scheme=scheme)
