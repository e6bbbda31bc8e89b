"""Sweeps: schemes x seeds x grid points, each a normal training run + evaluation (issue 6).

A sweep directory holds one run directory per trial (same layout as ``uavsec
train``: config.toml, clusters.json, metrics.csv, checkpoint.pt, policy.pt,
eval/), plus

- ``sweep.json``: the sweep's specification and every trial's name, scheme,
  seed, grid values, full overrides, status (pending / running / done / failed),
  error line and timings. Only the parent process writes it, atomically.
- ``summary.csv`` / ``aggregate.csv`` (:func:`summarize`): final metrics per
  trial, and mean / std / 95% Student-t CI / n per scheme x grid point.

Trials run on a local ``spawn`` process pool (one torch thread per worker) or
as Ray tasks. A re-run of the same command skips done trials and resumes the
others from their checkpoints.

This module does not import torch at import time: spawned workers import it
and must set their thread count before torch starts its thread pools.
"""
from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import hashlib
import io
import json
import math
import os
import re
import shutil
import socket
import time
import tomllib
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

from . import __version__
from .atomic import write_text_atomic
from .config import SCHEMES, Config, config_from_dict, load_config, parse_set, to_toml
from .errors import ConfigError, InputFileError, UavsecError

SWEEP_FILE = "sweep.json"
SWEEP_FORMAT, SWEEP_VERSION = "uavsec-sweep", 1
STATUSES = ("pending", "running", "done", "failed")
TRAIN_METRICS = ("fst_mbit", "avg_cum_secrecy_mbit", "avg_fairness", "avg_speed")  # metrics.csv columns
EVAL_METRICS = ("fst_mbit", "total_secrecy_mbit", "avg_fairness")                   # eval/summary.json keys
SUMMARY_METRICS = tuple(f"train_{m}" for m in TRAIN_METRICS) + tuple(f"eval_{m}" for m in EVAL_METRICS)
RAY_MISSING = "the ray backend needs `pip install 'uavsec[ray]'`"


# ---------------------------------------------------------------- parsing the command

def parse_seeds(text: str) -> list[int]:
    """``0-4`` -> [0..4], ``0,2,5`` -> [0, 2, 5]; ranges and lists mix (``0-2,7``)."""
    seeds: list[int] = []
    for part in str(text).split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ConfigError(f"--seeds: expected non-negative integers and ranges like 0-4 or 0,2,5, got {text!r}")
        lo, hi = int(m[1]), int(m[2]) if m[2] is not None else int(m[1])
        if hi < lo:
            raise ConfigError(f"--seeds: range {part.strip()} runs backwards (write {hi}-{lo})")
        seeds += range(lo, hi + 1)
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise ConfigError(f"--seeds: seed {dup[0]} given twice in {text!r}")
    return seeds


def parse_schemes(text: str) -> list[str]:
    """``sctpd,ben1,ben2`` -> a list of distinct known schemes."""
    schemes = [s.strip() for s in str(text).split(",") if s.strip()]
    for s in schemes:
        if s not in SCHEMES:
            raise ConfigError(f"--schemes: {s!r} is not one of {', '.join(SCHEMES)}")
    if not schemes:
        raise ConfigError(f"--schemes: give at least one of {', '.join(SCHEMES)}")
    if len(set(schemes)) != len(schemes):
        raise ConfigError(f"--schemes: a scheme is given twice in {text!r}")
    return schemes


def _split_top_level(raw: str) -> list[str]:
    """Split on commas outside brackets and quotes (so list and string values survive)."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in raw:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


@dataclass
class GridAxis:
    """One ``--grid KEY=V1,V2,...``: the config key, the values as typed (TOML) and as parsed."""

    key: str
    raw: list[str]
    values: list[Any] = field(default_factory=list)

    @property
    def expr(self) -> str:
        return f"{self.key}={','.join(self.raw)}"


def parse_grid(expr: str) -> GridAxis:
    """``scenario.jammer_max_power=0.1,0.3,0.5`` -> GridAxis; each value is checked against the config."""
    if "=" not in expr:
        raise ConfigError(f"--grid {expr!r}: expected KEY=V1,V2,..., e.g. scenario.jammer_max_power=0.1,0.3,0.5")
    key, raw = (s.strip() for s in expr.split("=", 1))
    if key in ("seed", "scheme"):
        raise ConfigError(f"--grid {key}: use --{key}s for that")
    raws = _split_top_level(raw)
    if any(r == "" for r in raws):
        raise ConfigError(f"--grid {expr!r}: empty value (expected KEY=V1,V2,...)")
    if "." not in key:
        raise ConfigError(f"--grid {key}: expected SECTION.KEY, e.g. scenario.num_users")
    values = []
    for r in raws:
        expr_r = f"{key}={r}"
        try:
            load_config(None, [expr_r])  # key and type of the value alone
        except ConfigError as exc:
            msg = str(exc).splitlines()[0]
            if msg.startswith(f"--set {expr_r}: "):  # unknown key or wrong type
                raise ConfigError(f"--grid {key}: value {r}: {msg.split(': ', 2)[-1]}") from None
            # otherwise a cross-field check (e.g. num_uavs vs uav_start): judged per trial, with its --set's
        values.append(parse_set(expr_r)[1])
    for i, v in enumerate(values):
        if v in values[:i]:
            raise ConfigError(f"--grid {key}: value {raws[i]} given twice")
    return GridAxis(key, raws, values)


def _slug(text: str) -> str:
    """A file-name-safe form of a typed value: quotes and spaces dropped, other odd characters -> '_'."""
    return re.sub(r"[^A-Za-z0-9._,+=-]", "_", text.replace('"', "").replace("'", "").replace(" ", "")) or "_"


def _toml_text(value: Any) -> Any:
    """Grid values as CSV/JSON scalars: numbers and strings as they are, lists as TOML text."""
    return json.dumps(value) if isinstance(value, list) else value


# ---------------------------------------------------------------- the specification

def _profiles() -> dict[str, dict[str, Any]]:
    from .train import PROFILES  # noqa: PLC0415  (lazy: train imports torch)

    return PROFILES


@dataclass
class SweepSpec:
    """What defines a sweep; two commands with equal specs are the same sweep (resumable)."""

    schemes: list[str]
    seeds: list[int]
    grid: list[GridAxis] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    config_path: str | None = None
    config_sha256: str | None = None
    profile: str | None = None
    episodes: int | None = None

    @classmethod
    def build(cls, schemes: str | Sequence[str], seeds: str | Sequence[int], grid: Sequence[str] = (),
              overrides: Sequence[str] = (), config_path: str | Path | None = None, profile: str | None = None,
              episodes: int | None = None) -> "SweepSpec":
        """Parse and check the command's options (one-line ConfigError on bad input)."""
        sch = parse_schemes(schemes) if isinstance(schemes, str) else parse_schemes(",".join(schemes))
        sds = parse_seeds(seeds) if isinstance(seeds, str) else parse_seeds(",".join(map(str, seeds)))
        axes = [parse_grid(g) for g in grid]
        keys = [a.key for a in axes]
        for k in keys:
            if keys.count(k) > 1:
                raise ConfigError(f"--grid {k}: given twice (list all its values in one --grid)")
        if profile is not None and profile not in _profiles():
            raise ConfigError(f"--profile: one of {', '.join(_profiles())}, got {profile!r}")
        if episodes is not None and episodes < 1:
            raise ConfigError(f"--episodes: must be >= 1, got {episodes}")
        sha = None
        if config_path is not None:
            path = Path(config_path)
            try:
                sha = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError as exc:
                raise ConfigError(f"{path}: cannot read config file ({exc.__class__.__name__})") from None
            config_path = str(path.resolve())
        spec = cls(sch, sds, axes, list(overrides), config_path, sha, profile, episodes)
        spec.trials()  # names unique, every configuration valid
        return spec

    # --- trials
    def _labels(self) -> list[str]:
        last = [a.key.rsplit(".", 1)[-1] for a in self.grid]
        return [lab if last.count(lab) == 1 else a.key for lab, a in zip(last, self.grid)]

    def trial_overrides(self, scheme: str, seed: int, point: Sequence[int]) -> list[str]:
        """Every ``--set`` of one trial, in order of precedence (later wins): base, scheme/seed, profile,
        --episodes, grid values."""
        out = list(self.overrides) + [f'scheme="{scheme}"', f"seed={seed}"]
        if self.profile is not None:
            out += [f"train.{k}={v}" for k, v in _profiles()[self.profile].items()]
        if self.episodes is not None:
            out.append(f"train.episodes={self.episodes}")
        return out + [f"{a.key}={a.raw[i]}" for a, i in zip(self.grid, point)]

    def trials(self) -> list["Trial"]:
        """The cartesian product scheme x seed x grid values, in that order, with readable unique names."""
        import itertools  # noqa: PLC0415

        labels = self._labels()
        out: list[Trial] = []
        for scheme in self.schemes:
            for seed in self.seeds:
                for point in itertools.product(*(range(len(a.raw)) for a in self.grid)):
                    name = "-".join([scheme, f"s{seed}"] + [f"{lab}={_slug(a.raw[i])}"
                                                            for lab, a, i in zip(labels, self.grid, point)])
                    grid = {a.key: _toml_text(a.values[i]) for a, i in zip(self.grid, point)}
                    out.append(Trial(name, scheme, seed, grid, self.trial_overrides(scheme, seed, point)))
        names = [t.name for t in out]
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"--grid: two trials would both be named {n!r}; write the values differently")
        for t in out:
            try:
                cfg = self.config_of(t)
            except ConfigError as exc:
                raise ConfigError("\n".join(f"trial {t.name}: {line}" for line in str(exc).splitlines())) from None
            t.episodes = cfg.train.episodes
        return out

    def config_of(self, trial: "Trial") -> Config:
        """The validated configuration of one trial."""
        return load_config(self.config_path, trial.overrides)

    # --- (de)serialisation and comparison
    def to_json(self) -> dict:
        d = asdict(self)
        d["grid"] = [{"key": a.key, "values": a.raw} for a in self.grid]
        return d

    @classmethod
    def from_json(cls, d: dict) -> "SweepSpec":
        axes = [GridAxis(g["key"], list(g["values"]), [parse_set(f"{g['key']}={r}")[1] for r in g["values"]])
                for g in d.get("grid", [])]
        return cls(list(d["schemes"]), [int(s) for s in d["seeds"]], axes, list(d.get("overrides", [])),
                   d.get("config_path"), d.get("config_sha256"), d.get("profile"), d.get("episodes"))

    def describe(self) -> dict[str, str]:
        """Field -> how the command spelled it (for the 'different sweep' message)."""
        return {
            "schemes": ",".join(self.schemes), "seeds": ",".join(map(str, self.seeds)),
            "grid": " ".join(f"--grid {a.expr}" for a in self.grid) or "(none)",
            "set": " ".join(f"--set {o}" for o in self.overrides) or "(none)",
            "config": self.config_path or "(none)",
            "config contents": (self.config_sha256 or "")[:12] or "(none)",
            "profile": self.profile or "(none)", "episodes": str(self.episodes or "(from profile/config)"),
        }

    def difference(self, other: "SweepSpec") -> str | None:
        """None when equal, else 'FIELD: THIS here vs THAT in sweep.json' for the first field that differs."""
        mine, theirs = self.describe(), other.describe()
        for k in mine:
            if mine[k] != theirs[k]:
                if k == "config contents":
                    return f"the config file {self.config_path} changed since the sweep started"
                return f"{k}: {mine[k]} here vs {theirs[k]} in {SWEEP_FILE}"
        return None


@dataclass
class Trial:
    """One trial: a run directory SWEEP/<name>/ and its record in sweep.json."""

    name: str
    scheme: str
    seed: int
    grid: dict[str, Any]
    overrides: list[str]
    episodes: int = 0
    status: str = "pending"
    error: str | None = None
    episodes_done: int = 0
    attempts: int = 0
    started_at: str | None = None
    finished_at: str | None = None
    train_s: float = 0.0
    train_cpu_s: float = 0.0
    eval_s: float = 0.0
    host: str | None = None
    eval: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict:
        return asdict(self)

    def merge(self, old: dict) -> None:
        """Carry the bookkeeping of an earlier invocation over (status is re-derived from the files)."""
        for k in ("status", "error", "episodes_done", "attempts", "started_at", "finished_at", "train_s",
                  "train_cpu_s", "eval_s", "host", "eval"):
            if k in old:
                setattr(self, k, old[k])
        if self.status not in STATUSES:
            self.status = "pending"


# ---------------------------------------------------------------- sweep.json

def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def read_sweep_file(sweep_dir: str | Path) -> dict:
    """The parsed sweep.json (one-line InputFileError if missing or malformed)."""
    path = Path(sweep_dir) / SWEEP_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFileError(f"{path}: not found; {Path(sweep_dir)} is not a sweep (make one with `uavsec sweep`)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: malformed JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != SWEEP_FORMAT or not isinstance(data.get("trials"), list):
        raise InputFileError(f"{path}: not a uavsec sweep file")
    if data.get("version") != SWEEP_VERSION:
        raise InputFileError(f"{path}: sweep file version {data.get('version')} (this uavsec reads {SWEEP_VERSION})")
    return data


def load_spec(sweep_dir: str | Path) -> SweepSpec:
    """The specification stored in SWEEP/sweep.json."""
    data = read_sweep_file(sweep_dir)
    try:
        return SweepSpec.from_json(data["spec"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(f"{Path(sweep_dir) / SWEEP_FILE}: spec is incomplete ({exc.__class__.__name__}: {exc})") from None


def write_sweep_file(sweep_dir: Path, spec: SweepSpec, trials: Sequence[Trial], meta: dict) -> None:
    data = {"format": SWEEP_FORMAT, "version": SWEEP_VERSION, "uavsec": __version__, **meta,
            "updated_at": _now(), "spec": spec.to_json(), "trials": [t.record() for t in trials]}
    write_text_atomic(sweep_dir / SWEEP_FILE, json.dumps(data, indent=1) + "\n")


@contextlib.contextmanager
def _sweep_lock(sweep_dir: Path) -> Iterator[None]:
    """One `uavsec sweep` per directory at a time (sweep.json has a single writer)."""
    try:
        import fcntl  # noqa: PLC0415
    except ImportError:  # pragma: no cover (not POSIX)
        yield
        return
    with open(sweep_dir / ".sweep.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UavsecError(f"{sweep_dir}: another `uavsec sweep` is running on this directory") from None
        yield


# ---------------------------------------------------------------- one trial (runs in a worker)

def trial_state(run_dir: str | Path) -> str:
    """'done' (policy + current evaluation), 'evaluate' (policy only), 'resume' (checkpoint) or 'fresh'."""
    from .bench import eval_is_current  # noqa: PLC0415

    run_dir = Path(run_dir)
    if (run_dir / "policy.pt").exists():
        return "done" if eval_is_current(run_dir) else "evaluate"
    return "resume" if (run_dir / "checkpoint.pt").exists() else "fresh"


def _limit_threads(n: int = 1) -> None:
    """One intra-op thread: on a shared CPU, N single-thread workers beat one N-thread process."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(n)
    import torch  # noqa: PLC0415

    torch.set_num_threads(n)


# Ctrl-C reaches every process of the terminal's group. In a pool worker it must neither kill an idle
# worker (that breaks the pool for the others) nor be lost before train() installs its own handler.
_WORKER = {"busy": False, "stop": False}


def _on_sigint(signum: int, frame: Any) -> None:
    """Busy outside train()'s loop (setup, evaluation): stop the trial; idle: remember, start nothing more."""
    if _WORKER["busy"]:
        raise KeyboardInterrupt
    _WORKER["stop"] = True


def _init_local_worker() -> None:
    """Pool initializer: the SIGINT policy above, one torch thread."""
    import signal  # noqa: PLC0415

    signal.signal(signal.SIGINT, _on_sigint)
    _limit_threads(1)


def _first_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{exc.__class__.__name__}: {text[:300]}" if not isinstance(exc, UavsecError) else text[:400]


def _episodes_in(metrics: Path) -> int:
    try:
        return max(0, metrics.read_bytes().count(b"\n") - 1)
    except OSError:
        return 0


def run_trial(task: dict) -> dict:
    """Train (fresh or resumed) and evaluate one trial; never raises (the result says what happened).

    ``task``: run_dir (absolute), config_toml (the resolved configuration), threads.
    """
    out: dict[str, Any] = {"status": "failed", "error": None, "host": f"{socket.gethostname()}:{os.getpid()}",
                           "train_s": 0.0, "train_cpu_s": 0.0, "eval_s": 0.0, "episodes_done": 0, "eval": {}}
    run_dir = Path(task["run_dir"])
    if _WORKER["stop"]:
        return out | {"status": "pending", "error": "interrupted before it started"}
    try:
        _WORKER["busy"] = True  # train() replaces the SIGINT handler while it trains (graceful stop)
        import torch  # noqa: PLC0415

        torch.set_num_threads(int(task.get("threads", 1)))
        from .bench import evaluate_run  # noqa: PLC0415
        from .train import train  # noqa: PLC0415

        started, cpu = time.time(), time.process_time()  # imports excluded (seconds on a busy machine)
        cfg = config_from_dict(tomllib.loads(task["config_toml"]))
        state = trial_state(run_dir)
        if state in ("fresh", "resume"):
            # fresh: whatever is there has no checkpoint, so nothing to keep
            train(cfg, run_dir, resume=state == "resume", force=state == "fresh", progress=False)
        out["train_s"], out["train_cpu_s"] = time.time() - started, time.process_time() - cpu
        out["episodes_done"] = _episodes_in(run_dir / "metrics.csv")
        if not (run_dir / "policy.pt").exists():  # Ctrl-C: train() checkpointed and returned early
            out.update(status="pending", error=f"interrupted after episode {out['episodes_done']}; re-run to resume")
            return out
        t_eval = time.time()
        if state != "done":
            evaluate_run(run_dir, force=True)
        out["eval_s"] = time.time() - t_eval
        summary = json.loads((run_dir / "eval" / "summary.json").read_text())
        out["eval"] = {m: float(summary[m]) for m in EVAL_METRICS}
        out["status"] = "done"
    except KeyboardInterrupt:
        out.update(status="pending", error="interrupted; re-run to resume from the last checkpoint")
    except Exception as exc:  # one trial's failure must not end the sweep; the line says why
        out["error"] = _first_line(exc)
        if not isinstance(exc, UavsecError) and run_dir.is_dir():
            with contextlib.suppress(OSError, UavsecError):
                write_text_atomic(run_dir / "error.log", traceback.format_exc())
                out["error"] += f" (traceback in {run_dir / 'error.log'})"
    finally:
        _WORKER["busy"] = False
    out["episodes_done"] = _episodes_in(run_dir / "metrics.csv")
    return out


# ---------------------------------------------------------------- backends

def default_workers() -> int:
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


class LocalBackend:
    """A ``spawn`` process pool; each worker uses one torch thread."""

    def __init__(self, workers: int):
        import multiprocessing  # noqa: PLC0415

        self.capacity = max(1, workers)
        self._ctx = multiprocessing.get_context("spawn")  # fork would copy the parent's torch thread pools
        self._pool = self._new_pool()

    def _new_pool(self) -> Any:
        from concurrent.futures import ProcessPoolExecutor  # noqa: PLC0415

        return ProcessPoolExecutor(self.capacity, mp_context=self._ctx, initializer=_init_local_worker)

    def submit(self, task: dict, gpus: float = 0) -> Any:
        from concurrent.futures.process import BrokenProcessPool  # noqa: PLC0415

        try:
            return self._pool.submit(run_trial, task)
        except BrokenProcessPool:  # a worker died (e.g. killed for memory): start a fresh pool
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(run_trial, task)

    def wait(self, handles: Sequence[Any], timeout: float) -> list[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait  # noqa: PLC0415

        return list(wait(handles, timeout=timeout, return_when=FIRST_COMPLETED).done)

    def result(self, handle: Any) -> dict:
        try:
            return handle.result()
        except Exception as exc:  # BrokenProcessPool: the worker process died
            return {"status": "failed", "error": f"worker process died ({_first_line(exc)})"}

    def close(self, abort: bool = False) -> None:
        if abort:
            for p in list(getattr(self._pool, "_processes", {}).values()):  # no public API to stop workers
                p.terminate()
        self._pool.shutdown(wait=not abort, cancel_futures=True)


class RayBackend:
    """Each trial a Ray task (1 CPU, 1 GPU when its device is cuda); joins ``address`` or starts a local Ray."""

    def __init__(self, workers: int | None, address: str | None):
        try:
            import ray  # noqa: PLC0415
        except ImportError:
            raise UavsecError(RAY_MISSING) from None
        import logging  # noqa: PLC0415

        self._ray = ray
        # worker output would break the live line; it stays in Ray's session logs
        kwargs: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
        try:
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=workers or default_workers(), include_dashboard=False, **kwargs)
        except Exception as exc:  # ConnectionError, RuntimeError, ...: say why in one line
            raise UavsecError(f"ray: cannot {'join ' + address if address else 'start a local Ray'} "
                              f"({_first_line(exc)})") from None
        self.resources = ray.cluster_resources()
        self.capacity = max(1, int(workers or self.resources.get("CPU", 1)))
        self._task = ray.remote(run_trial)

    def submit(self, task: dict, gpus: float = 0) -> Any:
        return self._task.options(num_cpus=1, num_gpus=gpus).remote(task | {"threads": 1})

    def wait(self, handles: Sequence[Any], timeout: float) -> list[Any]:
        ready, _ = self._ray.wait(list(handles), num_returns=1, timeout=timeout)
        return ready

    def result(self, handle: Any) -> dict:
        try:
            return self._ray.get(handle)
        except Exception as exc:  # RayTaskError, WorkerCrashedError, TaskCancelledError
            return {"status": "failed", "error": f"ray task failed ({_first_line(exc)})"}

    def close(self, abort: bool = False) -> None:
        self._ray.shutdown()  # with --address this only disconnects; the cluster keeps running


def make_backend(name: str, workers: int | None, address: str | None) -> LocalBackend | RayBackend:
    if name == "local":
        if address:
            raise ConfigError("--address: only with --backend ray")
        return LocalBackend(workers or default_workers())
    if name == "ray":
        return RayBackend(workers, address)
    raise ConfigError(f"--backend: 'local' or 'ray', got {name!r}")


# ---------------------------------------------------------------- the sweep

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


# ---------------------------------------------------------------- summary and aggregate

def _mean_last_tenth(rows: list[dict], column: str) -> float | None:
    """Mean of ``column`` over the last ceil(N/10) episodes (at least one)."""
    vals = [float(r[column]) for r in rows if r.get(column) not in (None, "")]
    if not vals:
        return None
    k = max(1, -(-len(vals) // 10))
    return sum(vals[-k:]) / k


def read_metrics_rows(path: Path) -> list[dict]:
    """metrics.csv as dicts ([] if missing)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return []
    rows = list(csv.DictReader(io.StringIO(text)))
    for i, r in enumerate(rows):
        for c in TRAIN_METRICS:
            try:
                float(r[c])
            except (KeyError, TypeError, ValueError):
                raise InputFileError(f"{path}: row {i + 2} column {c}: expected a number, got {r.get(c)!r}") from None
    return rows


def trial_summary(run_dir: Path) -> dict[str, float | None]:
    """Final metrics of one run: train_* = mean of the last 10% of episodes, eval_* from eval/summary.json."""
    rows = read_metrics_rows(run_dir / "metrics.csv")
    out: dict[str, float | None] = {f"train_{m}": _mean_last_tenth(rows, m) for m in TRAIN_METRICS}
    path = run_dir / "eval" / "summary.json"
    summ: dict = {}
    if path.exists():
        try:
            summ = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise InputFileError(f"{path}: malformed JSON ({exc})") from None
    for m in EVAL_METRICS:
        out[f"eval_{m}"] = float(summ[m]) if m in summ else None
    out["episodes"] = len(rows)
    return out


def t_quantile_975(dof: int) -> float:
    """Two-sided 95% Student-t quantile t_{0.975, dof}."""
    from scipy.stats import t  # noqa: PLC0415

    return float(t.ppf(0.975, dof))


def aggregate(rows: Sequence[dict], group_keys: Sequence[str], metrics: Sequence[str] = SUMMARY_METRICS) -> list[dict]:
    """Mean, sample std (ddof=1), 95% Student-t CI half-width t_{0.975,n-1} s / sqrt(n), and n per group.

    Groups keep the order of their first row; std and CI are None for n < 2; n counts the rows with a value.
    """
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in group_keys), []).append(r)
    out = []
    for key, members in groups.items():
        row: dict[str, Any] = dict(zip(group_keys, key))
        row["n"] = len(members)
        for m in metrics:
            vals = [float(r[m]) for r in members if r.get(m) is not None and r.get(m) != ""]
            n = len(vals)
            mean = sum(vals) / n if n else None
            std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n >= 2 else None
            row[f"{m}_mean"], row[f"{m}_std"] = mean, std
            row[f"{m}_ci95"] = t_quantile_975(n - 1) * std / math.sqrt(n) if std is not None else None
            row[f"{m}_n"] = n
        out.append(row)
    return out


def _csv_text(rows: Sequence[dict], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: ("" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c]))
                    for c in columns})
    return buf.getvalue()


def summarize(sweep_dir: str | Path) -> tuple[list[dict], list[dict]]:
    """Write SWEEP/summary.csv (one row per trial) and aggregate.csv (done trials per scheme x grid point)."""
    sweep_dir = Path(sweep_dir)
    data = read_sweep_file(sweep_dir)
    grid_keys: list[str] = [g["key"] for g in data.get("spec", {}).get("grid", [])]
    rows = []
    for i, t in enumerate(data["trials"]):
        try:
            row = {"trial": t["name"], "scheme": t["scheme"], "seed": int(t["seed"]), "status": t.get("status")}
            row |= {k: t.get("grid", {}).get(k) for k in grid_keys}
        except (KeyError, TypeError, ValueError) as exc:
            raise InputFileError(f"{sweep_dir / SWEEP_FILE}: trials[{i}] incomplete ({exc.__class__.__name__})") from None
        row |= trial_summary(sweep_dir / row["trial"])
        row |= {k: t.get(k) for k in ("train_s", "train_cpu_s", "eval_s")}
        rows.append(row)
    cols = ["trial", "scheme", "seed", *grid_keys, "status", "episodes", *SUMMARY_METRICS, "train_s", "train_cpu_s",
            "eval_s"]
    agg = aggregate([r for r in rows if r["status"] == "done"], ["scheme", *grid_keys])
    agg_cols = ["scheme", *grid_keys, "n"] + [f"{m}_{s}" for m in SUMMARY_METRICS for s in ("mean", "std", "ci95")]
    write_text_atomic(sweep_dir / "summary.csv", _csv_text(rows, cols))
    write_text_atomic(sweep_dir / "aggregate.csv", _csv_text(agg, agg_cols))
    return rows, agg


# ---------------------------------------------------------------- tables for the terminal

def _fmt(v: Any, nd: int = 1) -> str:
    if v is None or v == "":
        return "-"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def trial_table(trials: Sequence[Trial]) -> str:
    """Plain-text table: one line per trial with status, episodes, times and the evaluation's numbers."""
    head = ("trial", "status", "episodes", "train_s", "eval FST", "eval secrecy", "eval fairness")
    lines = [[t.name, t.status, f"{t.episodes_done}/{t.episodes}", _fmt(float(t.train_s), 0),
              _fmt(t.eval.get("fst_mbit")), _fmt(t.eval.get("total_secrecy_mbit")),
              _fmt(t.eval.get("avg_fairness"), 3)] for t in trials]
    widths = [max(len(h), *(len(r[i]) for r in lines)) if lines else len(h) for i, h in enumerate(head)]
    text = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    text += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in lines]
    text += [f"  {t.name}: {t.error}" for t in trials if t.error]
    return "\n".join(text)


def aggregate_table(agg: Sequence[dict], grid_keys: Sequence[str]) -> str:
    """Plain-text table: eval FST / secrecy / fairness as mean +- 95% CI per scheme x grid point."""
    head = ["scheme", *grid_keys, "n", "eval FST", "eval secrecy", "eval fairness"]

    def pm(r: dict, m: str, nd: int) -> str:
        mean, ci = r.get(f"{m}_mean"), r.get(f"{m}_ci95")
        return "-" if mean is None else (f"{mean:.{nd}f}" + (f" +- {ci:.{nd}f}" if ci is not None else ""))

    lines = [[str(r["scheme"]), *(str(r[k]) for k in grid_keys), str(r["n"]), pm(r, "eval_fst_mbit", 1),
              pm(r, "eval_total_secrecy_mbit", 1), pm(r, "eval_avg_fairness", 3)] for r in agg]
    widths = [max(len(h), *(len(r[i]) for r in lines)) if lines else len(h) for i, h in enumerate(head)]
    return "\n".join(["  ".join(h.ljust(w) for h, w in zip(head, widths))]
                     + ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in lines])
