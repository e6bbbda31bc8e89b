"""Running a sweep: prepare the directory, schedule trials on a backend, keep sweep.json current."""
from __future__ import annotations

import contextlib
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import to_toml
from ..errors import InputFileError, UavsecError
from .backends import RayBackend, _episodes_in, default_workers, make_backend
from .spec import STATUSES, SWEEP_FILE, SweepSpec, Trial
from .store import (
    _now,
    _sweep_lock,
    load_spec,
    read_sweep_file,
    trial_state,
    write_sweep_file,
)
from .summary import summarize


@dataclass
class SweepResult:
    """What a sweep invocation ended with."""

    out_dir: Path
    trials: list[Trial]
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(t.status == status for t in self.trials)


def _prepare_dir(out: Path, spec: SweepSpec, force: bool) -> list[Trial]:
    """Check the directory against the spec; returns the trials with earlier bookkeeping merged."""
    trials = spec.trials()
    old: dict[str, dict] = {}
    if force:  # start over: the old sweep's trials and any folder a new trial would use
        names = {t.name for t in trials}
        if (out / SWEEP_FILE).exists():
            with contextlib.suppress(InputFileError):
                names |= {str(r.get("name", "")) for r in read_sweep_file(out)["trials"] if isinstance(r, dict)}
        for name in names:
            if name and "/" not in name and name not in (".", "..") and (out / name).is_dir():
                shutil.rmtree(out / name)
        for f in ("summary.csv", "aggregate.csv", SWEEP_FILE):
            (out / f).unlink(missing_ok=True)
    elif (out / SWEEP_FILE).exists():
        data = read_sweep_file(out)
        diff = spec.difference(load_spec(out))
        if diff:
            raise UavsecError(f"{out}: holds a different sweep ({diff}); repeat its command, "
                              f"use another --out, or pass --force to start it over")
        old = {str(r.get("name")): r for r in data["trials"] if isinstance(r, dict)}
    elif out.is_dir() and any(p.name != ".sweep.lock" for p in out.iterdir()):
        raise UavsecError(f"{out}: exists and is not a sweep (no {SWEEP_FILE}); choose another --out or pass --force")
    for t in trials:
        if t.name in old:
            t.merge(old[t.name])
        t.status = "done" if trial_state(out / t.name) == "done" else ("failed" if t.status == "failed" else "pending")
        if t.status == "done":
            t.error = None
    return trials


def _progress(total: int, initial: int, enabled: bool) -> Any:
    from tqdm.auto import tqdm  # noqa: PLC0415

    return tqdm(total=total, initial=initial, desc="sweep", unit="ep", disable=not enabled, dynamic_ncols=True)


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, backend: str = "local", workers: int | None = None,
              address: str | None = None, force: bool = False, progress: bool = True,
              command: str | None = None) -> SweepResult:
    """Run (or continue) every trial of ``spec`` under ``out_dir``; writes sweep.json, summary.csv, aggregate.csv.

    Done trials are skipped, interrupted ones resume from their checkpoints, failed ones are retried.
    Ctrl-C once: running trials checkpoint after their current episode and the sweep stops (resumable);
    twice: stop at once.
    """
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise UavsecError(f"{out}: is a file, but the sweep needs a folder here")
    out.mkdir(parents=True, exist_ok=True)
    with _sweep_lock(out):
        trials = _prepare_dir(out, spec, force)
        old_meta = {}
        if (out / SWEEP_FILE).exists():
            old_meta = {k: v for k, v in read_sweep_file(out).items() if k == "created_at"}
        meta = {"created_at": old_meta.get("created_at", _now()), "backend": backend,
                "workers": workers, "address": address, "command": command}
        todo = [t for t in trials if t.status != "done"]
        for t in todo:
            t.status, t.error = "pending", None  # failed trials are retried
        write_sweep_file(out, spec, trials, meta)
        result = SweepResult(out, trials)
        if todo:
            result.interrupted = _execute(out, spec, trials, todo, meta, backend, workers, address, progress)
        write_sweep_file(out, spec, trials, meta)
        summarize(out)
    return result


def _execute(out: Path, spec: SweepSpec, trials: list[Trial], todo: list[Trial], meta: dict, backend: str,
             workers: int | None, address: str | None, progress: bool) -> bool:
    """The scheduling loop: at most ``capacity`` trials in flight, so 'running' means running."""
    configs = {t.name: spec.config_of(t) for t in todo}
    if backend == "local" and workers is None:
        workers = min(default_workers(), len(todo))
    be = make_backend(backend, workers, address)
    if isinstance(be, RayBackend):
        need_gpu = any(c.train.device.startswith("cuda") for c in configs.values())
        if need_gpu and not be.resources.get("GPU"):
            be.close()
            raise UavsecError("train.device=cuda, but the Ray cluster has no GPU (set train.device=\"cpu\")")
    meta["workers"] = be.capacity
    # seed-major order (all schemes of seed 0, then seed 1, ...): a sweep cut short still
    # holds every scheme at the seeds it reached, which is what a comparison needs
    queue = sorted(todo, key=lambda t: spec.seeds.index(t.seed))  # stable: keeps scheme x grid order
    inflight: dict[Any, Trial] = {}
    seen = {t.name: (t.episodes if t.status == "done" else _episodes_in(out / t.name / "metrics.csv"))
            for t in trials}
    bar = _progress(sum(t.episodes for t in trials), sum(min(seen[t.name], t.episodes) for t in trials), progress)
    stopping = aborted = False

    def refresh() -> None:
        for t in inflight.values():
            n = min(t.episodes, _episodes_in(out / t.name / "metrics.csv"))
            if n > seen[t.name]:
                bar.update(n - seen[t.name])
                seen[t.name] = n
        counts = {s: sum(t.status == s for t in trials) for s in STATUSES}
        bar.set_postfix_str(f"trials {counts['done']}/{len(trials)} done, {counts['running']} running, "
                            f"{counts['failed']} failed", refresh=True)

    try:
        while queue or inflight:
            try:
                while queue and not stopping and len(inflight) < be.capacity:
                    t = queue.pop(0)
                    gpus = 1 if configs[t.name].train.device.startswith("cuda") and backend == "ray" else 0
                    task = {"run_dir": str(out / t.name), "config_toml": to_toml(configs[t.name]), "threads": 1}
                    inflight[be.submit(task, gpus)] = t
                    t.status, t.error, t.started_at, t.finished_at = "running", None, _now(), None
                    t.attempts += 1
                    write_sweep_file(out, spec, trials, meta)
                if not inflight:
                    break
                for h in be.wait(list(inflight), timeout=1.0):
                    t = inflight.pop(h)
                    res = be.result(h)
                    t.status, t.error = res.get("status", "failed"), res.get("error")
                    if stopping and t.status == "failed" and isinstance(be, RayBackend):  # we cancelled it
                        t.status, t.error = "pending", "interrupted; re-run to resume from the last checkpoint"
                    for k in ("episodes_done", "host", "eval"):
                        if k in res:
                            setattr(t, k, res[k])
                    t.train_s += float(res.get("train_s", 0.0))  # over all attempts
                    t.train_cpu_s += float(res.get("train_cpu_s", 0.0))
                    t.eval_s += float(res.get("eval_s", 0.0))
                    t.finished_at = _now()
                    if t.status == "done" and seen[t.name] < t.episodes:
                        bar.update(t.episodes - seen[t.name])
                        seen[t.name] = t.episodes
                    write_sweep_file(out, spec, trials, meta)
                refresh()
            except KeyboardInterrupt:
                if stopping:
                    raise
                stopping = True
                bar.write(f"interrupted: {len(inflight)} running trial(s) checkpoint after their current episode; "
                          "Ctrl-C again to stop at once")
                if isinstance(be, RayBackend):
                    for h in inflight:
                        be._ray.cancel(h)
    except KeyboardInterrupt:
        aborted = True
    finally:
        for t in inflight.values():
            if t.status == "running":
                t.status, t.error = "pending", "interrupted; re-run to resume from the last checkpoint"
        bar.close()
        be.close(abort=aborted)
        write_sweep_file(out, spec, trials, meta)
    if aborted:
        raise KeyboardInterrupt
    return stopping
