"""Finding runs and loading what they saved, for the figures and the claims check.

Layouts understood by :func:`find_runs`:

- a runs folder (default ``runs/``; also ``figures/data/``): one run per scheme in
  ``<dir>/<scheme>*/`` (a folder whose name starts with the scheme and whose
  ``config.toml`` says that scheme); with several, the newest by ``metrics.csv`` mtime;
- a single run folder (it has ``metrics.csv`` itself): that run, for its scheme;
- a sweep folder (it has ``sweep.json``): every ``done`` trial, grouped by scheme, so
  the seeds of one grid point are drawn as mean and 95% band. Training-curve figures
  use one grid point: the grid of the first done trial (or, for a scheme that lacks
  it, that scheme's first grid point); the sweep figure uses every trial.

Per-slot data come only from the evaluation's MCAP through :func:`uavsec.export.episode_tables`.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import pandas as pd

from ..atomic import read_json
from ..config import Config, load_config
from ..errors import InputFileError, UavsecError
from ..sweep import SWEEP_FILE, read_sweep_file
from .style import SCHEME_ORDER

if TYPE_CHECKING:  # pragma: no cover
    from ..clustering import Clustering
    from ..scenario import Scenario

# the metrics.csv contract (uavsec.metrics.EPISODE_COLUMNS / PER_AGENT), repeated here so that finding
# runs does not import the environment (and scikit-learn) just to check column names
EPISODE_COLUMNS = ("episode", "slots", "avg_cum_reward", "avg_cum_secrecy_mbit", "avg_fairness", "fst_mbit",
                   "total_secrecy_mbit", "avg_speed")
PER_AGENT = ("actor_loss", "critic_loss", "accel_violation", "distance_violation", "arrived", "energy_left")

UAV_SLOT_COLUMNS = ("slot", "uav", "x", "y", "speed", "heading", "power_w", "energy_j", "accel_violation",
                    "distance_violation", "scheduled_user", "secrecy_rate_mbps", "fairness_index", "fairness_met")
USER_SLOT_COLUMNS = ("slot", "user", "cluster", "x", "y", "secrecy_rate_mbps", "fairness_factor",
                     "cum_secrecy_mbit", "scheduled")
FINAL_METRICS = ("fst_mbit", "total_secrecy_mbit", "avg_fairness")
LAST_FRACTION = 0.1  # "final" training metrics = mean of the last 10% of episodes


def agents_of(cfg: Config) -> list[str]:
    """D1..DM, then J unless the scheme has no jammer (Ben2)."""
    return [f"D{m + 1}" for m in range(cfg.scenario.num_uavs)] + (["J"] if cfg.has_jammer else [])


def _display(path: Path) -> str:
    """A path as the user would type it: relative to the working folder where possible."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve())) or "."
    except ValueError:
        return str(path)


def read_metrics(path: Path, agents: Sequence[str]) -> pd.DataFrame:
    """``metrics.csv`` checked for the columns the figures need (``uavsec.metrics.metric_columns``)."""
    try:
        df = pd.read_csv(path)
    except FileNotFoundError:
        raise InputFileError(f"{path}: not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not a readable CSV ({exc.__class__.__name__})") from None
    need = list(EPISODE_COLUMNS) + [f"{p}_{a}" for a in agents for p in PER_AGENT]
    missing = [c for c in need if c not in df.columns]
    if missing:
        more = " ..." if len(missing) > 4 else ""
        raise InputFileError(f"{path}: missing column(s) {', '.join(missing[:4])}{more} "
                             "(expected the columns of uavsec.metrics.metric_columns)")
    if df.empty:
        raise InputFileError(f"{path}: has no episodes yet")
    bad = [c for c in need if not pd.api.types.is_numeric_dtype(df[c]) and not df[c].isna().all()]
    if bad:
        raise InputFileError(f"{path}: column {bad[0]} is not numeric")
    return df.sort_values("episode").reset_index(drop=True)


def final_metrics(df: pd.DataFrame, columns: Sequence[str] = FINAL_METRICS) -> dict[str, float]:
    """Mean of the last 10% of episodes (at least one) of each column."""
    n = max(1, math.ceil(LAST_FRACTION * len(df)))
    return {c: float(df[c].iloc[-n:].mean()) for c in columns}


@dataclass
class RunData:
    """One run folder: its configuration and training metrics, with lazy access to the evaluation."""

    path: Path
    config: Config
    metrics: pd.DataFrame

    @property
    def scheme(self) -> str:
        return self.config.scheme

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def agents(self) -> list[str]:
        return agents_of(self.config)

    def clustering(self) -> "Clustering":
        from ..clustering import load_clustering  # noqa: PLC0415 (scikit-learn: imported only when needed)
        return load_clustering(self.path / "clusters.json")

    def scenario(self) -> "Scenario":
        from ..scenario import build_scenario
        return build_scenario(self.config, self.clustering())

    def _eval_hint(self) -> str:
        run = _display(self.path)
        return f"no evaluation in {run}/eval: run `uavsec eval --bench {self.scheme} --run {run}`"

    def summary(self) -> dict:
        """``eval/summary.json`` of the evaluation."""
        path = self.path / "eval" / "summary.json"
        if not path.exists():
            raise InputFileError(self._eval_hint())
        return read_json(path)

    def has_summary(self) -> bool:
        return (self.path / "eval" / "summary.json").exists()

    def require_eval(self, summary: bool = False) -> None:
        """One line naming `uavsec eval` when ``eval/episode.mcap`` (or ``summary.json``) is missing."""
        name = "summary.json" if summary else "episode.mcap"
        if not (self.path / "eval" / name).exists():
            raise InputFileError(self._eval_hint())

    def episode_tables(self) -> dict[str, pd.DataFrame]:
        """``uav_slots`` and ``user_slots`` of ``eval/episode.mcap``, through uavsec's exporter."""
        path = self.path / "eval" / "episode.mcap"
        if not path.exists():
            raise InputFileError(self._eval_hint())
        try:
            from ..export import episode_tables
        except ImportError:
            raise UavsecError("per-slot figures read eval/episode.mcap through uavsec.export, "
                              "which this installation lacks") from None
        tables = episode_tables(path)
        for name, cols in (("uav_slots", UAV_SLOT_COLUMNS), ("user_slots", USER_SLOT_COLUMNS)):
            missing = [c for c in cols if c not in tables.get(name, pd.DataFrame()).columns]
            if missing:
                raise InputFileError(f"{path}: exported {name} lacks column(s) {', '.join(missing)}")
        return tables


def load_run(path: str | Path) -> RunData:
    """A run folder: ``config.toml`` + ``metrics.csv`` (one line naming what is missing otherwise)."""
    path = Path(path)
    if not path.is_dir():
        raise InputFileError(f"{_display(path)}: not a folder (expected a run folder with config.toml and metrics.csv)")
    if not (path / "config.toml").exists():
        raise InputFileError(f"{_display(path)}: no config.toml here, so not a uavsec run "
                             "(make one with `uavsec train`)")
    cfg = load_config(path / "config.toml")
    return RunData(path, cfg, read_metrics(path / "metrics.csv", agents_of(cfg)))


@dataclass
class Trial:
    """One trial of a sweep (``sweep.json``)."""

    name: str
    scheme: str
    seed: int
    grid: dict
    path: Path


def read_sweep(sweep_dir: str | Path) -> list[Trial]:
    """The ``done`` trials of ``SWEEP/sweep.json`` whose folder exists."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / SWEEP_FILE
    trials = []
    for i, row in enumerate(read_sweep_file(sweep_dir)["trials"]):
        try:
            if row.get("status", "done") != "done":
                continue
            t = Trial(str(row["name"]), str(row["scheme"]), int(row.get("seed", 0)), dict(row.get("grid") or {}),
                      sweep_dir / str(row["name"]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputFileError(f"{path}: trials[{i}] lacks name/scheme ({exc.__class__.__name__})") from None
        if (t.path / "metrics.csv").exists():
            trials.append(t)
    return trials


def _grid_key(grid: Mapping) -> str:
    return json.dumps(grid, sort_keys=True, default=str)


@dataclass
class RunSet:
    """The runs found for each scheme (lazily loaded) and how to make the missing ones."""

    source: Path
    paths: dict[str, list[Path]]
    trials: list[Trial] | None = None
    note: str = ""
    _cache: dict[str, list[RunData]] = field(default_factory=dict, repr=False)

    @property
    def is_sweep(self) -> bool:
        return self.trials is not None

    def schemes(self) -> list[str]:
        return [s for s in SCHEME_ORDER if self.paths.get(s)] + sorted(s for s in self.paths
                                                                         if s not in SCHEME_ORDER and self.paths[s])

    def has(self, scheme: str) -> bool:
        return bool(self.paths.get(scheme))

    def missing_message(self, scheme: str) -> str:
        where = _display(self.source)
        if self.is_sweep:
            return (f"no done {scheme} trial in {where}/sweep.json: run "
                    f"`uavsec sweep --schemes {scheme} --out {where}`")
        return f"no {scheme} run under {where}/: run `uavsec train --bench {scheme}`"

    def require(self, scheme: str) -> list[RunData]:
        """The loaded runs (seeds) of ``scheme``; a one-line error naming the command that makes one."""
        if not self.has(scheme):
            raise UavsecError(self.missing_message(scheme))
        if scheme not in self._cache:
            self._cache[scheme] = [load_run(p) for p in self.paths[scheme]]
        return self._cache[scheme]

    def metrics(self, schemes: Sequence[str]) -> dict[str, list[pd.DataFrame]]:
        """scheme -> metrics tables of its seeds, for every scheme in ``schemes`` (all required)."""
        return {s: [r.metrics for r in self.require(s)] for s in schemes}

    def metrics_by_seed(self, schemes: Sequence[str]) -> dict[str, dict[int, pd.DataFrame]]:
        """scheme -> seed -> metrics table, for the schemes of ``schemes`` that have runs."""
        return {s: {r.seed: r.metrics for r in self.require(s)} for s in schemes if self.has(s)}


def _scheme_of(run_dir: Path) -> str | None:
    try:
        return load_config(run_dir / "config.toml").scheme
    except UavsecError:
        return None


def find_runs(runs_dir: str | Path = "runs", schemes: Sequence[str] = SCHEME_ORDER,
              explicit: Mapping[str, str | Path] | None = None) -> RunSet:
    """Locate the run(s) of each scheme in ``runs_dir`` (see the module docstring); ``explicit``
    (``--run SCHEME=DIR``) overrides the search for its schemes."""
    root = Path(runs_dir)
    explicit = dict(explicit or {})
    paths: dict[str, list[Path]] = {}
    trials = None
    note = ""
    if (root / "sweep.json").exists():
        trials = read_sweep(root)
        ref = _grid_key(trials[0].grid) if trials else ""
        for s in schemes:
            mine = [t for t in trials if t.scheme == s]
            if not mine:
                continue
            key = ref if any(_grid_key(t.grid) == ref for t in mine) else _grid_key(mine[0].grid)
            paths[s] = [t.path for t in mine if _grid_key(t.grid) == key]
        if trials and trials[0].grid:
            note = f"training curves use the sweep's grid point {ref}"
    elif (root / "metrics.csv").exists():
        s = _scheme_of(root)
        if s is not None:
            paths[s] = [root]
    elif root.is_dir():
        for s in schemes:
            cands = [d for d in root.iterdir() if d.is_dir() and d.name.startswith(s)
                     and (d / "metrics.csv").exists() and _scheme_of(d) == s]
            if cands:
                paths[s] = [max(cands, key=lambda d: (d / "metrics.csv").stat().st_mtime)]
    elif root.exists():
        raise InputFileError(f"{_display(root)}: not a folder (expected a runs, sweep or figures/data folder)")
    for s, p in explicit.items():
        p = Path(p)
        if not (p / "metrics.csv").exists():
            raise InputFileError(f"--run {s}={_display(p)}: no metrics.csv there (train it with "
                                 f"`uavsec train --bench {s} --out {_display(p)}`)")
        paths[s] = [p]
    return RunSet(root, paths, trials, note)


def sweep_frame(trials: Sequence[Trial]) -> pd.DataFrame:
    """One row per sweep trial: name, scheme, seed, one column per grid parameter, and the final
    FST, total secrecy throughput and fairness (from ``eval/summary.json`` where the trial was
    evaluated, else the mean of its last 10% of training episodes; column ``source`` says which)."""
    rows = []
    for t in trials:
        run = load_run(t.path)
        if run.has_summary():
            summ = run.summary()
            vals = {c: float(summ[c]) for c in FINAL_METRICS}
            source = "eval"
        else:
            vals, source = final_metrics(run.metrics), "train"
        rows.append({"name": t.name, "scheme": t.scheme, "seed": t.seed, **t.grid, **vals, "source": source})
    return pd.DataFrame(rows)
