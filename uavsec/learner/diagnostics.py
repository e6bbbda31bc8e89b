"""How well the critics fit their TD targets over a replay buffer (paper claim 7: "the critic loss goes to ~0").

The critic loss of ``metrics.csv`` is an absolute number, so "near 0" needs a scale. Here every stored
transition's squared TD error (the loss of :meth:`MADDPG.critic_step`, alg:algorithm1) is set against the
variance of the targets it is fitted to, and split into the agent's last step (``done``: no bootstrap; the
+-kappa_ar arrival term of eqn:4.31) and all others.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .buffer import Batch, ReplayBuffer
from .maddpg import MADDPG


@dataclass(frozen=True)
class CriticFit:
    """One agent's fit over the active transitions of a buffer."""

    transitions: int          # active transitions
    mean_sq_td_error: float   # the critic loss over all of them
    terminal_share: float     # of the summed squared error, the part from the agent's last steps
    target_var: float         # variance of the TD targets y of the other (bootstrapped) transitions
    unexplained: float        # their mean squared TD error / target_var (0: a perfect fit)
    mean_abs_reward: float    # mean |r| of those transitions, the scale of one slot


def whole_buffer(buffer: ReplayBuffer) -> Batch:
    """Every stored transition as one batch, oldest row first in storage order."""
    return buffer._view(buffer.storage[: len(buffer)])


@torch.no_grad()
def critic_fit(agent: MADDPG, batch: Batch) -> list[CriticFit]:
    """Per agent (env order), the squared TD errors of ``batch`` and what they are relative to."""
    y = agent.td_target(batch)                                            # (A, B)
    with agent._autocast():
        err2 = (agent.critic(batch.obs, batch.act).to(y.dtype) - y).square()
    active, done = batch.active.t() > 0, batch.done.t() > 0
    out = []
    for i in range(y.shape[0]):
        act, boot = active[i], active[i] & ~done[i]
        total = err2[i][act].sum()
        out.append(CriticFit(
            transitions=int(act.sum()), mean_sq_td_error=float(err2[i][act].mean()),
            terminal_share=float(err2[i][act & done[i]].sum() / total) if total > 0 else 0.0,
            target_var=float(y[i][boot].var()), unexplained=float(err2[i][boot].mean() / y[i][boot].var()),
            mean_abs_reward=float(batch.rew.t()[i][boot].abs().mean())))
    return out
