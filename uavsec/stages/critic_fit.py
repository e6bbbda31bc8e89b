"""Claim 7 with a scale: how well a run's final critics fit their TD targets (:mod:`uavsec.learner.diagnostics`),
from the learner and replay buffer of ``RUN/checkpoint.pt``."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

from ..env.core import SecureUavEnv
from ..learner import MADDPG, ReplayBuffer
from ..learner.diagnostics import CriticFit, critic_fit
from ..markdown import table_head, table_row
from ..runfiles.folder import RunFiles, load_run_config, load_run_scenario
from .checkpoint import load_checkpoint, load_learner_state
from .train import make_learner


NO_CHECKPOINT_HINT = "committed data keeps only policy.pt; a run or sweep folder that trained has one"


def load_trained(run_dir: str | Path) -> tuple[SecureUavEnv, MADDPG, ReplayBuffer, int]:
    """A run's environment and the learner and replay buffer of its ``checkpoint.pt``, with the checkpoint's
    episode (its critics and buffer: what ``policy.pt`` lacks)."""
    files = RunFiles(Path(run_dir))
    state = load_checkpoint(files.checkpoint, f"not found ({NO_CHECKPOINT_HINT})")
    cfg = load_run_config(run_dir)
    env = SecureUavEnv(cfg, load_run_scenario(run_dir, cfg))
    agent, buffer = make_learner(cfg, env)
    return env, agent, buffer, load_learner_state(state, files.checkpoint, agent, buffer)


def run_critic_fit(run_dir: str | Path) -> tuple[int, dict[str, CriticFit]]:
    """(episode of the checkpoint, each agent's :class:`CriticFit` over the checkpoint's whole buffer)."""
    env, agent, buffer, episode = load_trained(run_dir)
    return episode, dict(zip(env.agents, critic_fit(agent, buffer.latest(len(buffer)))))


def _cell(value: float, fmt: str) -> str:
    return format(value, fmt) if math.isfinite(value) else "-"


def critic_fit_table(fits: Mapping[str, tuple[int, Mapping[str, CriticFit]]]) -> str:
    """Markdown, one row per run and agent: the critic loss over the buffer and what it is relative to."""
    heads = ["run", "episode", "agent", "transitions", "critic loss (mean sq. TD error)", "from last steps",
             "var of the targets", "unexplained", "RMS TD error / mean reward"]
    lines = table_head(heads)
    for run, (episode, per_agent) in fits.items():
        for a, f in per_agent.items():
            cells = [_cell(f.mean_sq_td_error, ".4f"), _cell(f.terminal_share, ".1%"), _cell(f.target_var, ".1f"),
                     _cell(f.unexplained, ".2%"), _cell(f.rms_per_reward, ".2f")]
            lines.append(table_row([run, episode, a, f.transitions, *cells]))
    return "\n".join(lines) + "\n"
