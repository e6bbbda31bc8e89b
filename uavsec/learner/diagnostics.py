"""How well the critics fit their TD targets over a replay buffer (paper claim 7: "the critic loss goes to ~0").

The critic loss of ``metrics.csv`` is an absolute number, so "near 0" needs a scale. Here every stored
transition's squared TD error (:meth:`MADDPG.td_errors`, what ``critic_step`` minimises, alg:algorithm1) is
set against the variance of the targets it is fitted to, and split into the agent's last step (``done``: no bootstrap; the
+-kappa_ar arrival term of eqn:4.31) and all others. Undefined ratios (no such transitions, targets that
do not vary, rewards that are all 0) are NaN.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .buffer import Batch
from .maddpg import MADDPG


@dataclass(frozen=True)
class CriticFit:
    """One agent's fit over the active transitions of a batch (the last three over the bootstrapped ones)."""

    transitions: int          # active transitions
    mean_sq_td_error: float   # the critic loss over all of them
    terminal_share: float     # of the summed squared error, the part from the agent's last steps
    target_var: float         # variance of the TD targets y of the bootstrapped (not last) transitions
    unexplained: float        # their mean squared TD error / target_var: 1 - R^2 of the fit (0: perfect)
    rms_per_reward: float     # their RMS TD error / their mean |r|: the error in slots of reward


def _ratio(num: Tensor | float, den: Tensor | float) -> float:
    num, den = float(num), float(den)
    return num / den if den > 0 and math.isfinite(num) else math.nan


def _mean(x: Tensor) -> float:
    return float(x.mean()) if x.numel() else math.nan


@torch.no_grad()
def critic_fit(agent: MADDPG, batch: Batch) -> list[CriticFit]:
    """Per agent (env order), the squared TD errors of ``batch`` and what they are relative to."""
    if batch.rew.shape[0] == 0:   # the networks cannot run on no rows
        return [CriticFit(0, *[math.nan] * 5) for _ in range(batch.rew.shape[1])]
    err2, y = agent.td_errors(batch)                                      # (A, B) each
    active, done = batch.active.t() > 0, batch.done.t() > 0
    out = []
    for i in range(y.shape[0]):
        act, boot = active[i], active[i] & ~done[i]
        target_var = float(y[i][boot].var(correction=0)) if boot.any() else math.nan
        out.append(CriticFit(
            transitions=int(act.sum()), mean_sq_td_error=_mean(err2[i][act]),
            terminal_share=_ratio(err2[i][act & done[i]].sum(), err2[i][act].sum()),
            target_var=target_var, unexplained=_ratio(_mean(err2[i][boot]), target_var),
            rms_per_reward=_ratio(math.sqrt(_mean(err2[i][boot])) if boot.any() else math.nan,
                                  _mean(batch.rew.t()[i][boot].abs()))))
    return out
