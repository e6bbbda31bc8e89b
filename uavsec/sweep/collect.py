"""Copy a sweep's finished trials, small files only, into a folder meant for version control.

A long sweep runs outside the work tree (its checkpoints are large and change every few
episodes); each trial's results are committed as soon as it is done. :func:`collect_results`
makes that one step: DEST becomes a sweep folder of its own (sweep.json, summary.csv,
aggregate.csv) that `uavsec plot`, `uavsec claims` and `uavsec eval --bench all --runs-dir`
read like the original, and that `uavsec sweep --out DEST` could continue.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..errors import InputFileError, UavsecError
from ..runfiles.atomic import atomic_dir, write_text_atomic
from ..runfiles.runs import RunFiles
from .spec import SWEEP_FILE, SweepSpec
from .store import read_sweep_file, trial_state
from .summary import summarize


def _small_files(run: RunFiles) -> list[Path]:
    """What a finished trial needs to be evaluated, plotted and claimed again (no checkpoint.pt, no peeks)."""
    return [run.config, run.clusters, run.metrics, run.policy, run.episode_log, run.summary]


def _copy_trial(src: Path, dest: Path) -> None:
    """Replace DEST/<trial> by the trial's small files, all at once; mtimes kept (eval stays current)."""
    with atomic_dir(dest, force=True) as tmp:
        s, d = RunFiles(src), RunFiles(tmp)
        for a, b in zip(_small_files(s), _small_files(d)):
            b.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(a, b)


def _check_dest(src: Path, dest: Path, spec: SweepSpec) -> dict[str, dict]:
    """DEST is new, empty, or an earlier collection of this sweep; returns its trial records by name."""
    if dest.resolve() == src.resolve():
        raise UavsecError(f"{dest}: is the sweep itself; collect into another folder")
    if dest.exists() and not dest.is_dir():
        raise UavsecError(f"{dest}: is a file, but the collection needs a folder here")
    if not (dest / SWEEP_FILE).exists():
        if dest.exists() and any(dest.iterdir()):
            raise UavsecError(f"{dest}: not empty and holds no {SWEEP_FILE}; collect into a new folder")
        return {}
    old = read_sweep_file(dest)
    try:
        old_spec = SweepSpec.from_json(old["spec"])
    except (KeyError, TypeError, ValueError):
        raise InputFileError(f"{dest / SWEEP_FILE}: spec is incomplete") from None
    if not spec.extends(old_spec):
        raise UavsecError(f"{dest}: holds the results of another sweep ({old_spec.describe()}); "
                          "collect into a new folder")
    return {t["name"]: t for t in old.get("trials", [])}


def _unfinished(record: dict) -> dict:
    """A trial that is not done reads pending in the collection (its partial state stays behind)."""
    return record | {"status": "pending", "error": None}


def collect_results(sweep_dir: str | Path, dest: str | Path) -> list[str]:
    """Copy every done trial of ``sweep_dir`` into ``dest`` and write dest's sweep.json and summaries.

    Per trial: config.toml, clusters.json, metrics.csv, policy.pt, eval/episode.mcap and
    eval/summary.json (a few hundred kB). Trials collected earlier and since started over in the
    sweep keep their collected copy. Other folders in DEST (e.g. a tour) are left alone.
    Returns the names of the trials copied now.
    """
    src, dest = Path(sweep_dir), Path(dest)
    data = read_sweep_file(src)
    try:
        spec = SweepSpec.from_json(data["spec"])
    except (KeyError, TypeError, ValueError):
        raise InputFileError(f"{src / SWEEP_FILE}: spec is incomplete") from None
    old = _check_dest(src, dest, spec)
    dest.mkdir(parents=True, exist_ok=True)
    copied, records = [], []
    for rec in data["trials"]:
        name = rec["name"]
        if rec.get("status") == "done" and trial_state(src / name) == "done":
            _copy_trial(src / name, dest / name)
            copied.append(name)
            records.append(rec)
        elif old.get(name, {}).get("status") == "done" and trial_state(dest / name) == "done":
            records.append(old[name])
        else:
            records.append(_unfinished(rec))
    write_text_atomic(dest / SWEEP_FILE, json.dumps(data | {"trials": records}, indent=1) + "\n")
    summarize(dest)
    return copied
