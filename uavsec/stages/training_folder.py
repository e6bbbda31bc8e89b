"""A training run's folder: made or reopened (``--resume``, ``--force``), locked while one process trains in it,
and what a resumed run takes from the stored one (its configuration, the fields it may change)."""
from __future__ import annotations

import contextlib
import shutil
from pathlib import Path
from typing import Any, Callable

import torch

from ..atomic import check_folder, exclusive_lock, write_text_atomic
from ..config import Config, to_toml, with_overrides
from ..errors import InputFileError, UavsecError
from ..learner import resolve_precision
from ..learner.maddpg import check_device
from ..runfiles.clusters import write_clusters
from ..model.scenario import Scenario, build_scenario
from ..runfiles.folder import RunFiles, load_run_config, load_run_scenario
from .checkpoint import load_checkpoint

RESUME_MAY_CHANGE = ("episodes", "threads", "device")   # train.* fields a resumed run takes from the caller's cfg


def resolve_run_config(cfg: Config) -> tuple[Config, str | None]:
    """The configuration as it runs here: ``train.precision`` resolved (auto -> fp32 or bf16), and the note."""
    precision, note = resolve_precision(cfg.train.precision, cfg.train.device)
    return with_overrides(cfg, {"train": {"precision": precision}}), note


def episodes_logged(metrics: Path) -> int:
    """Rows of a run's metrics.csv (0 if there is none)."""
    return max(len(metrics.read_text().splitlines()) - 1, 0) if metrics.exists() else 0


def reopen_run_dir(cfg: Config, files: RunFiles, notify: Callable[[str], None]) -> tuple[Config, bool]:
    """``--resume``: the run's own config (to the episode target given now) and whether a checkpoint continues it.

    A run killed before its first checkpoint has nothing to lose, so it starts over from its
    ``config.toml``; one with trained work but no checkpoint (a ``policy.pt``, or at least
    ``checkpoint_every`` logged episodes) is refused rather than wiped.
    """
    has_checkpoint = files.checkpoint.exists()   # a run to resume at all: checked by refuse_before_writing
    run_cfg = load_run_config(files.root)
    if run_cfg.scheme != cfg.scheme:
        raise UavsecError(f"{files.root}: is a {run_cfg.scheme} run, not {cfg.scheme}; pass --scheme {run_cfg.scheme}")
    # resuming may extend a run, and may run it with other threads or on another device (RESUME_MAY_CHANGE)
    run_cfg = with_overrides(run_cfg, {"train": {k: getattr(cfg.train, k) for k in RESUME_MAY_CHANGE}})
    if has_checkpoint:
        return run_cfg, True
    logged = episodes_logged(files.metrics)
    if files.policy.exists() or logged >= run_cfg.train.checkpoint_every:
        raise InputFileError(f"{files.checkpoint}: missing, so the {logged} trained episode(s) in {files.root} "
                             "cannot be continued; --force starts the run over")
    notify(f"note: {files.root} stopped before its first checkpoint; starting it again from its config.toml")
    shutil.rmtree(files.root)
    files.root.mkdir(parents=True)
    return run_cfg, False


def prepare_run_dir(cfg: Config, files: RunFiles, resume: bool, force: bool,
                     notify: Callable[[str], None]) -> tuple[Config, bool]:
    """Check a new run's directory (made by :func:`training_lock`; emptied with ``force``) or reopen a
    stored one; returns (config to use, whether a checkpoint is resumed)."""
    if resume:
        return reopen_run_dir(cfg, files, notify)
    if files.holds_run() and not force:
        raise UavsecError(f"{files.root}: a run already exists; pass --resume to continue it or --force to replace it")
    if force:   # the folder exists (made by training_lock); all of it goes but the lock this process holds
        for child in files.root.iterdir():
            if child == files.lock:
                continue
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    return cfg, False


def training_lock(files: RunFiles, resume: bool) -> contextlib.AbstractContextManager[None]:
    """One training per run directory at a time: a second `uavsec train` (or sweep trial) on a folder
    being trained would interleave two runs' checkpoints. A folder that does not exist yet is created
    here unless resuming (then it is refused as missing, below)."""
    if not files.root.is_dir():
        if resume:
            return contextlib.nullcontext()
        check_folder(files.root, "the run")
        files.root.mkdir(parents=True, exist_ok=True)
    return exclusive_lock(files.lock, f"{files.root}: another `uavsec train` is training in this "
                                                    "folder; wait for it to end, or use another --out")


def resume_conflicts(stored: Config, cfg: Config, keys: set[tuple[str, ...]]) -> list[str]:
    """The fields among ``keys`` (those a command set explicitly) on which ``cfg`` differs from the stored run's
    configuration, as 'key = new (the run has old)'; the RESUME_MAY_CHANGE fields may differ."""
    cfg = resolve_run_config(cfg)[0]   # the stored precision is resolved too

    def value(c: Any, key: tuple[str, ...]) -> Any:
        for part in key:
            c = getattr(c, part)
        return c

    return [f"{'.'.join(k)} = {value(cfg, k)!r} (the run has {value(stored, k)!r})" for k in sorted(keys)
            if not (k[0] == "train" and k[-1] in RESUME_MAY_CHANGE) and value(cfg, k) != value(stored, k)]


def resume_defaults(run_dir: str | Path | None, scheme: str | None, episodes: int | None,
                    target_given: bool) -> tuple[str | None, int | None]:
    """What ``uavsec train --resume`` takes from the stored run when the command does not say it.

    The scheme defaults to the run's; the episode target defaults to the run's own
    ``train.episodes`` unless ``episodes`` or another target (``target_given``: a profile, or
    ``--set train.episodes``) is given. Without a stored ``config.toml`` nothing changes.
    """
    if run_dir is None or not RunFiles(Path(run_dir)).config.is_file():
        return scheme, episodes
    stored = load_run_config(run_dir)
    if episodes is None and not target_given:
        episodes = stored.train.episodes
    return scheme or stored.scheme, episodes


def open_run(cfg: Config, files: RunFiles, resume: bool, force: bool, progress: bool,
              notify: Callable[[str], None]) -> tuple[Config, Scenario, dict | None]:
    """Prepare the run directory and the process: returns (config as it runs, scenario, checkpoint or None).

    A new run writes ``clusters.json``; a resumed one reads its checkpoint and its stored clustering. Either
    way :func:`record_config` writes ``config.toml`` once the learner's state is in place.
    """
    cfg, resuming = prepare_run_dir(cfg, files, resume, force, notify)
    cfg, note = resolve_run_config(cfg)   # config.toml says what ran
    if note and progress:   # with the progress bar, which shows the precision too
        notify(f"note: {note}")
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    if resuming:
        state = load_checkpoint(files.checkpoint)
        return cfg, load_run_scenario(files.root, cfg), state
    scenario = build_scenario(cfg)
    write_clusters(scenario.clustering, files.clusters)
    return cfg, scenario, None


def record_config(cfg: Config, files: RunFiles) -> None:
    """Write ``config.toml`` (atomically; precision resolved) unless it already says ``cfg``: a new run's, or a
    resumed run's that runs otherwise (:data:`RESUME_MAY_CHANGE`: an extended episode target, other threads
    or device), so that the file says what the run trained. Called after the checkpoint is restored, so a
    checkpoint that does not fit leaves the folder as it was."""
    text = to_toml(cfg)
    if not files.config.is_file() or files.config.read_text() != text:
        write_text_atomic(files.config, text)


def refuse_before_writing(cfg: Config, files: RunFiles, resume: bool, force: bool) -> None:
    """What can be refused before the lock file or the folder is made: a device torch cannot see, nothing to
    resume, and --force on a folder that holds something other than a run (it would all be deleted)."""
    check_device(cfg.train.device)
    if resume and not (files.checkpoint.exists() or files.config.exists()):
        raise InputFileError(f"{files.root}: no uavsec run to resume (no checkpoint.pt); drop --resume to start one")
    if not (force and not resume and files.root.is_dir()):
        return
    try:
        others = files.foreign_entries()
    except OSError as exc:
        raise UavsecError(f"{files.root}: cannot list the folder ({exc.strerror})") from None
    if others:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        what = f"a uavsec run, but it also holds {shown}" if files.holds_run() else \
            f"not a uavsec run (it holds {shown})"
        raise UavsecError(f"{files.root}: is {what}; --force would delete them: move them or give another --out")
