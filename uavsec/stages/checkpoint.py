"""``checkpoint.pt``: the complete training state at an episode boundary (networks, targets, optimisers,
replay buffer, torch RNG, episode counter, metrics so far), written atomically and read without
executing code from it; a resumed run replays exactly the episodes after it."""
from __future__ import annotations

from pathlib import Path

import torch

from .. import __version__
from ..atomic import atomic_path
from ..config import Config, to_toml
from ..errors import InputFileError
from ..learner import MADDPG, ReplayBuffer, safe_torch_load
from ..runfiles.folder import RunFiles
from ..runfiles.metrics_table import write_metrics

CHECKPOINT_VERSION = 2  # 2: autograd networks, warm-up, saturation column


def save_checkpoint(files: RunFiles, cfg: Config, agent: MADDPG, buffer: ReplayBuffer, episode: int,
                    rows: list[dict]) -> None:
    """Write the complete training state atomically (temp file + rename)."""
    state = {
        "format": "uavsec-checkpoint", "version": CHECKPOINT_VERSION, "uavsec": __version__,
        "scheme": cfg.scheme, "config_toml": to_toml(cfg), "episode": episode,
        "agent": agent.state_dict(), "buffer": buffer.state_dict(),
        "torch_rng": torch.get_rng_state(), "metrics": rows,
    }
    with atomic_path(files.checkpoint) as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: Path, missing: str = "no checkpoint to resume from") -> dict:
    """Load a checkpoint without executing code from it (``weights_only=True``); a missing file is
    the one line ``PATH: {missing}``, in which the caller says what the file was needed for."""
    if not path.exists():
        raise InputFileError(f"{path}: {missing}")
    state = safe_torch_load(path, "checkpoint")
    if not isinstance(state, dict) or state.get("format") != "uavsec-checkpoint":
        raise InputFileError(f"{path}: not a uavsec checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise InputFileError(f"{path}: checkpoint version {state.get('version')} (this uavsec reads {CHECKPOINT_VERSION})")
    return state


def restore_checkpoint(state: dict, files: RunFiles, agent: MADDPG, buffer: ReplayBuffer,
                   columns: list[str]) -> tuple[list[dict], int]:
    """Load a checkpoint into the learner, buffer and torch RNG; returns (metrics rows so far, last episode).

    metrics.csv is rewritten from the checkpoint, dropping rows logged after it.
    """
    episode = load_learner_state(state, files.checkpoint, agent, buffer)
    torch.set_rng_state(state["torch_rng"])
    rows = list(state["metrics"])
    write_metrics(files.metrics, columns, rows)
    return rows, episode


def load_learner_state(state: dict, checkpoint: Path, agent: MADDPG, buffer: ReplayBuffer) -> int:
    """Load a checkpoint's learner and replay buffer into ``agent`` and ``buffer``; returns its episode.
    Whatever does not fit is one line naming ``checkpoint``."""
    try:
        agent.load_state_dict(state["agent"], where=str(checkpoint))
        buffer.load_state_dict(state["buffer"])
        return int(state["episode"])
    except InputFileError as exc:
        raise InputFileError(f"{checkpoint}: {exc}" if str(checkpoint) not in str(exc) else str(exc)) from None
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise InputFileError(f"{checkpoint}: does not fit this scenario ({str(exc).splitlines()[0][:160]})") from None
