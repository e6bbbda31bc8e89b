"""What the fairness latch is worth along a plan, and what that worth is to a learner with discount gamma.

The latch I_m (eqn:4.17) sets once cluster m's Jain index reaches k_f; from then on every scheduled
bit of its users counts with factor 1 instead of eqn:4.18's factor, which turns negative above R_max.
:func:`latch_value` flies one plan twice through the same physics: as configured, and with the latch
disabled (k_f above any Jain index, so eqn:4.18 holds throughout and the scheduler of eqn:4.19 follows
it). The latch changes only the factors and the schedule, never a trajectory or a power, so the two
flights have the same slots, and their per-slot, per-D FST (eqn:4.20) differ by what the latch earns.

A learner sees that gain through its return: the critic's target at slot n is
sum_j gamma^j r[n + j], so a gain g[n'] that arrives at slot n' is worth gamma^(n' - n) g[n'] to the
decision at slot n (:func:`discounted`). Under fair scheduling every agent's reward carries the sum of
the D's R^ins, weighted kappa_th, or kappa_nth once the UAV is returning (eqn:4.32), so a D's gain in Mbit
is its part of what the latch adds to every reward, before those weights. Ben1 is rewarded on the total
secrecy throughput instead: the latch changes its FST, not its reward.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..config import Config
from ..env.core import SecureUavEnv, SlotRecord
from ..errors import InputFileError
from ..markdown import table_head, table_row
from ..model.scenario import Scenario
from ..runfiles.export import episode_tables
from .metrics import fst_per_slot_by_d, latched_from_slot, run_episode
from .plan_csv import Plan, commands_table, plan_agents, plan_policy


@dataclass(frozen=True)
class LatchValue:
    """Per-slot FST by D (N slots x M D's, Mbit) with the latch as configured and with it disabled."""

    ds: list[str]                      # D1..DM
    fst_with: np.ndarray               # (N, M)
    fst_without: np.ndarray            # (N, M)
    latched_from: dict[str, int | None]  # first slot of I_m = 1 (eqn:4.17), as configured

    @property
    def gain(self) -> np.ndarray:
        """(N, M) what the latch adds to each D's FST in each slot (Mbit)."""
        return self.fst_with - self.fst_without


def episode_plan(mcap: Path, cfg: Config) -> Plan:
    """The commands an episode log recorded (speed, heading, power of every UAV in every slot from 1), as a
    plan that flies the logged episode again: what `uavsec latch --episode` replays."""
    uav = episode_tables(mcap)["uav_slots"]
    agents, _ = plan_agents(cfg)
    uav = uav[(uav["slot"] >= 1) & uav["uav"].isin(agents)]
    if uav.empty:
        raise InputFileError(f"{mcap}: the log has no slot of {', '.join(agents)} (an episode of another scheme?)")
    index = uav["uav"].map({a: i for i, a in enumerate(agents)})
    values = np.column_stack([uav["slot"], index, uav[["speed", "heading", "power_w"]].fillna(0.0)])
    return Plan(agents, commands_table(mcap, values.tolist(), agents), str(mcap))   # a finished UAV logs no power


def without_latch(cfg: Config) -> Config:
    """``cfg`` with a latch that never sets: a Jain index is at most 1, so k_f = inf is never reached
    (not a configuration a user may write: `config check` keeps k_f in (0, 1])."""
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, k_f=math.inf))


def _fly(cfg: Config, scenario: Scenario, plan: Plan) -> tuple[SecureUavEnv, list[SlotRecord]]:
    """The plan's slot records in a fresh environment of ``cfg``."""
    env = SecureUavEnv(cfg, scenario)
    return env, run_episode(env, plan_policy(plan), max_slots=plan.num_slots)


def latch_value(cfg: Config, scenario: Scenario, plan: Plan) -> LatchValue:
    """Fly ``plan`` with the latch as configured and with it disabled; each flight's per-slot FST by D."""
    env, with_latch = _fly(cfg, scenario, plan)
    _, without = _fly(without_latch(cfg), scenario, plan)
    if len(with_latch) != len(without):  # the latch moves no UAV: a mismatch is a bug, not an input
        raise RuntimeError(f"the flights differ in length ({len(with_latch)} and {len(without)} slots)")
    return LatchValue([f"D{m + 1}" for m in range(env.num_d)], fst_per_slot_by_d(env, with_latch),
                      fst_per_slot_by_d(env, without), latched_from_slot(env, with_latch))


def discounted(gain: np.ndarray, gamma: float) -> np.ndarray:
    """V[n] = sum_{j >= 0} gamma^j gain[n + j] along axis 0 (slot n is row n - 1): the part of the
    return from slot n on that ``gain`` makes, V[n] = gain[n] + gamma V[n + 1]."""
    value = np.zeros_like(gain, dtype=float)
    ahead = np.zeros(gain.shape[1:])
    for n in range(gain.shape[0] - 1, -1, -1):
        ahead = gain[n] + gamma * ahead
        value[n] = ahead
    return value


def discounted_by_gamma(value: LatchValue, gammas: Sequence[float]) -> dict[float, np.ndarray]:
    """``{gamma: discounted(value.gain, gamma)}``: what the table and the figure both show."""
    return {g: discounted(value.gain, g) for g in gammas}


def latch_table(value: LatchValue, worth: Mapping[float, np.ndarray], at: Sequence[int]) -> str:
    """Markdown: each D's FST with and without the latch, the slot it set, and per gamma of ``worth``
    (:func:`discounted_by_gamma`) the latch's gain discounted to each slot of ``at`` (slots past the episode
    are left out)."""
    slots = [s for s in at if 1 <= s <= value.gain.shape[0]]
    lines = table_head(["D", "FST with the latch (Mbit)", "latch disabled", "gain", "latched from slot"])
    for m, d in enumerate(value.ds):
        slot = value.latched_from[d]
        lines.append(table_row([d, f"{value.fst_with[:, m].sum():.1f}", f"{value.fst_without[:, m].sum():.1f}",
                                f"{value.gain[:, m].sum():+.1f}", "never" if slot is None else slot]))
    lines += ["", *table_head(["gamma", "D"] + [f"worth at slot {s}" for s in slots])]
    for gamma, w in worth.items():
        lines += [table_row([f"{gamma:g}", d, *(f"{w[s - 1, m]:+.1f}" for s in slots)]) for m, d in enumerate(value.ds)]
    return "\n".join(lines) + "\n"
