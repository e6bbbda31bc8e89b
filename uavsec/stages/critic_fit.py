"""Claim 7 with a scale: how well a run's final critics fit their TD targets (:mod:`uavsec.learner.diagnostics`),
from the learner and replay buffer of ``RUN/checkpoint.pt``."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

from ..env.core import SecureUavEnv
from ..errors import InputFileError
from ..learner.diagnostics import CriticFit, critic_fit, whole_buffer
from ..runfiles.runs import RunFiles, load_run_config, load_run_scenario
from .train import load_checkpoint, make_learner


def run_critic_fit(run_dir: str | Path) -> tuple[int, dict[str, CriticFit]]:
    """(episode of the checkpoint, each agent's :class:`CriticFit` over the checkpoint's whole buffer)."""
    files = RunFiles(Path(run_dir))
    state = load_checkpoint(files.checkpoint)
    cfg = load_run_config(run_dir)
    env = SecureUavEnv(cfg, load_run_scenario(run_dir, cfg))
    agent, buffer = make_learner(cfg, env)
    try:
        agent.load_state_dict(state["agent"], where=str(files.checkpoint))
        buffer.load_state_dict(state["buffer"])
    except (KeyError, RuntimeError, ValueError) as exc:
        raise InputFileError(f"{files.checkpoint}: does not fit this run ({str(exc).splitlines()[0][:160]})") from None
    return int(state["episode"]), dict(zip(env.agents, critic_fit(agent, whole_buffer(buffer))))


def critic_fit_table(fits: Mapping[str, tuple[int, Mapping[str, CriticFit]]]) -> str:
    """Markdown, one row per run and agent: the critic loss over the buffer and what it is relative to."""
    heads = ["run", "episode", "agent", "transitions", "critic loss (mean sq. TD error)", "from last steps",
             "var of the targets", "unexplained", "RMS TD error / mean |reward|"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for run, (episode, per_agent) in fits.items():
        for a, f in per_agent.items():
            lines.append(f"| {run} | {episode} | {a} | {f.transitions} | {f.mean_sq_td_error:.4f} | "
                         f"{f.terminal_share:.1%} | {f.target_var:.1f} | {f.unexplained:.2%} | "
                         f"{f.mean_sq_td_error ** 0.5 / f.mean_abs_reward:.2f} |")
    return "\n".join(lines) + "\n"
