"""Running a sweep: prepare the directory, schedule trials on a backend, keep sweep.json current."""
from __future__ import annotations

import contextlib
import shutil
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

from ..config import SCHEMES, to_toml
from ..errors import InputFileError, UavsecError
from ..runfiles.folder import RunFiles
from ..runfiles.sweep_file import STATUSES, SWEEP_FILE, Trial, read_sweep_file
from .backends import RayBackend, _episodes_in, default_workers, make_backend
from .spec import SweepSpec, is_trial_name
from .store import (
    SWEEP_LOCK,
    _now,
    _sweep_lock,
    load_spec,
    trial_state,
    write_sweep_file,
)
from .summary import summarize

_INTERRUPTED = "interrupted; re-run to resume from the last checkpoint"


@dataclass
class SweepResult:
    """What a sweep invocation ended with."""

    out_dir: Path
    trials: list[Trial]
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(t.status == status for t in self.trials)


def sweep_spec(out_dir: str | Path, *, schemes: str | None = None, seeds: str | None = None,
               grid: Sequence[str] = (), overrides: Sequence[str] = (), config_path: str | Path | None = None,
               profile: str | None = None, episodes: int | None = None, force: bool = False) -> SweepSpec:
    """The sweep a ``uavsec sweep`` command means: with no option that defines a sweep, the one stored in
    ``out_dir`` is continued (unless ``force``); otherwise the options build it (default: all three
    schemes, seed 0)."""
    given = schemes is not None or seeds is not None or grid or overrides or config_path or profile or episodes
    if not given and (Path(out_dir) / SWEEP_FILE).exists() and not force:
        return load_spec(Path(out_dir))
    return SweepSpec.build(",".join(SCHEMES) if schemes is None else schemes, "0" if seeds is None else seeds,
                           grid, overrides, config_path, profile, episodes)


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
            if is_trial_name(name) and (out / name).is_dir():
                shutil.rmtree(out / name)
        for f in ("summary.csv", "aggregate.csv", SWEEP_FILE):
            (out / f).unlink(missing_ok=True)
    elif (out / SWEEP_FILE).exists():
        data = read_sweep_file(out)
        stored = load_spec(out)
        diff = None if spec.extends(stored) else spec.difference(stored)
        if diff:
            raise UavsecError(f"{out}: holds a different sweep ({diff}); repeat its command (more seeds or "
                              f"schemes extend it), use another --out, or pass --force to start it over")
        old = {str(r.get("name")): r for r in data["trials"] if isinstance(r, dict)}
    elif out.is_dir() and any(p.name != SWEEP_LOCK for p in out.iterdir()):
        raise UavsecError(f"{out}: exists and is not a sweep (no {SWEEP_FILE}); choose another --out or pass --force")
    for t in trials:
        if t.name in old:
            t.merge(old[t.name])
        state = trial_state(out / t.name)
        evaluated = RunFiles(out / t.name).eval.summary.is_file()
        if state == "evaluate" and evaluated:   # its evaluation looks older than policy.pt (a fresh clone's file
            state = "done"                      # times): kept, not replaced; --force starts the trial over
        if state == "fresh" and evaluated:
            raise UavsecError(f"{out / t.name}: holds a finished trial (its evaluation) but no policy.pt or checkpoint.pt "
                              "(collected results?), which the sweep would train again from scratch; pass --force to do "
                              "that, or use another --out")
        t.status = "done" if state == "done" else ("failed" if t.status == "failed" else "pending")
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
    Ctrl-C once, or SIGTERM (passed on to the local workers): running trials checkpoint after their
    current episode and the sweep stops (resumable); Ctrl-C twice: stop at once.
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
        result = SweepResult(out, trials)
        if todo or not (out / SWEEP_FILE).exists():   # nothing to do: sweep.json stays as it is
            write_sweep_file(out, spec, trials, meta)
        if todo:
            result.interrupted = _execute(out, spec, trials, todo, meta, backend, workers, address, progress)
            write_sweep_file(out, spec, trials, meta)
        summarize(out)
    return result


def _execute(out: Path, spec: SweepSpec, trials: list[Trial], todo: list[Trial], meta: dict, backend: str,
             workers: int | None, address: str | None, progress: bool) -> bool:
    """Run ``todo`` on the backend; returns whether Ctrl-C stopped the sweep (a second Ctrl-C re-raises)."""
    configs = {t.name: spec.config_of(t) for t in todo}
    if backend == "local" and workers is None:
        workers = min(default_workers(), len(todo))
    be = _open_backend(backend, workers, address, configs)
    meta["workers"] = be.capacity
    run = _Schedule(out, spec, trials, todo, meta, be, configs, progress)
    aborted = False
    try:
        with _sigterm_stops(run):
            run.loop()
    except KeyboardInterrupt:
        aborted = True
    finally:
        run.close(aborted)
    if aborted:
        raise KeyboardInterrupt
    return run.stopping


@contextlib.contextmanager
def _sigterm_stops(run: "_Schedule") -> Iterator[None]:
    """SIGTERM to the sweep (``kill PID``; a background sweep ignores Ctrl-C) is its first Ctrl-C, told to the
    workers too: the running trials checkpoint after their current episode and go back to pending.
    The handler only raises a flag, which the scheduling loop reads at least once a second (nothing is
    cut short mid-bookkeeping); more SIGTERMs change nothing (SIGKILL stops at once)."""
    def on_term(signum: int, frame: Any) -> None:
        run.term_requested = True

    try:
        old = signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread: no handler
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)


def _open_backend(backend: str, workers: int | None, address: str | None, configs: dict[str, Any]) -> Any:
    """The backend; a Ray cluster without a GPU refuses trials that train on cuda."""
    be = make_backend(backend, workers, address)
    if isinstance(be, RayBackend):
        need_gpu = any(c.train.device.startswith("cuda") for c in configs.values())
        if need_gpu and not be.resources.get("GPU"):
            be.close()
            raise UavsecError("train.device=cuda, but the Ray cluster has no GPU (set train.device=\"cpu\")")
    return be


class _Schedule:
    """The scheduling loop: at most ``capacity`` trials in flight, so 'running' means running;
    sweep.json is rewritten on every change and the progress bar counts episodes."""

    def __init__(self, out: Path, spec: SweepSpec, trials: list[Trial], todo: list[Trial], meta: dict, be: Any,
                 configs: dict[str, Any], progress: bool):
        self.out, self.spec, self.trials, self.meta, self.be, self.configs = out, spec, trials, meta, be, configs
        # trials under way (a checkpoint) first, so a resumed sweep finishes what it started; then seed-major
        # (all schemes of seed 0, then seed 1, ...), so a sweep cut short still holds every scheme at the
        # seeds it reached, which is what a comparison needs. Stable: keeps the scheme x grid order.
        self.queue = sorted(todo, key=lambda t: (not RunFiles(out / t.name).checkpoint.exists(),
                                                 spec.seeds.index(t.seed)))
        self.inflight: dict[Any, Trial] = {}
        self.seen = {t.name: (t.episodes if t.status == "done" else _episodes_in(RunFiles(out / t.name).metrics))
                     for t in trials}
        self.bar = _progress(sum(t.episodes for t in trials),
                             sum(min(self.seen[t.name], t.episodes) for t in trials), progress)
        self.stopping = False
        self.term_requested = False   # set by SIGTERM (:func:`_sigterm_stops`)

    def _save(self) -> None:
        write_sweep_file(self.out, self.spec, self.trials, self.meta)

    def loop(self) -> None:
        """Submit, wait, collect until every trial ended; the first Ctrl-C stops submitting."""
        while self.queue or self.inflight:
            try:
                self._submit_ready()
                if not self.inflight:
                    break
                for handle in self.be.wait(list(self.inflight), timeout=1.0):
                    self._collect(handle)
                self._refresh()
                if self.term_requested and not self.stopping:
                    self._stop(by_sigterm=True)
            except KeyboardInterrupt:
                if self.stopping:
                    raise
                self._stop()

    def _submit_ready(self) -> None:
        while self.queue and not self.stopping and len(self.inflight) < self.be.capacity:
            t = self.queue.pop(0)
            cfg = self.configs[t.name]
            gpus = 1 if cfg.train.device.startswith("cuda") and isinstance(self.be, RayBackend) else 0
            task = {"run_dir": str(self.out / t.name), "config_toml": to_toml(cfg), "threads": 1}
            self.inflight[self.be.submit(task, gpus)] = t
            t.status, t.error, t.started_at, t.finished_at = "running", None, _now(), None
            t.episodes_at_start = _episodes_in(RunFiles(self.out / t.name).metrics)
            t.attempts += 1
            self._save()

    def _collect(self, handle: Any) -> None:
        """Record a finished trial's result (times add up over attempts)."""
        t = self.inflight.pop(handle)
        res = self.be.result(handle)
        t.status, t.error = res.get("status", "failed"), res.get("error")
        if self.stopping and t.status == "failed" and isinstance(self.be, RayBackend):  # we cancelled it
            t.status, t.error = "pending", _INTERRUPTED
        for key in ("episodes_done", "host", "eval"):
            if key in res:
                setattr(t, key, res[key])
        t.train_s += float(res.get("train_s", 0.0))
        t.train_cpu_s += float(res.get("train_cpu_s", 0.0))
        t.eval_s += float(res.get("eval_s", 0.0))
        t.finished_at = _now()
        if t.status == "done" and self.seen[t.name] < t.episodes:
            self.bar.update(t.episodes - self.seen[t.name])
            self.seen[t.name] = t.episodes
        self._save()

    def _refresh(self) -> None:
        """Advance the bar by the episodes the running trials logged; show the trial counts."""
        for t in self.inflight.values():
            n = min(t.episodes, _episodes_in(RunFiles(self.out / t.name).metrics))
            if n > self.seen[t.name]:
                self.bar.update(n - self.seen[t.name])
                self.seen[t.name] = n
        counts = {s: sum(t.status == s for t in self.trials) for s in STATUSES}
        self.bar.set_postfix_str(f"trials {counts['done']}/{len(self.trials)} done, {counts['running']} running, "
                                 f"{counts['failed']} failed", refresh=True)

    def _stop(self, by_sigterm: bool = False) -> None:
        """First Ctrl-C or SIGTERM: submit no more; running trials checkpoint after their current episode.
        A SIGTERM reached this process only, so the local workers are told (a Ctrl-C reached them all)."""
        self.stopping = True
        again = "SIGKILL" if by_sigterm else "Ctrl-C again"
        self.bar.write(f"interrupted: {len(self.inflight)} running trial(s) checkpoint after their current episode; "
                       f"{again} to stop at once")
        if isinstance(self.be, RayBackend):
            for handle in self.inflight:
                self.be._ray.cancel(handle)
        elif by_sigterm:
            self.be.stop_gracefully()

    def close(self, aborted: bool) -> None:
        """Trials still in flight go back to pending (resumable); the backend closes (at once if ``aborted``)."""
        for t in self.inflight.values():
            if t.status == "running":
                t.status, t.error = "pending", _INTERRUPTED
        self.bar.close()
        self.be.close(abort=aborted)
        self._save()
