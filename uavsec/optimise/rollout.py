"""Rollouts on the environment itself: cheap snapshots, flying a command table, and the score.

:class:`~uavsec.env.SecureUavEnv` replaces its state arrays every slot and never
writes into them afterwards (its class docstring), so a shallow copy of the
instance dictionary is a complete snapshot: restoring it puts every reference
back. ``tests/test_optimise.py`` checks that a restored environment flies the
same slots again, so a change of that contract is caught there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..env.core import SecureUavEnv, SlotRecord

Snapshot = dict

INFEASIBLE = 1e4        # Mbit subtracted from an infeasible plan's score: below every feasible one
PENALTY_VIOLATION = 200.0  # per violation flag (C3, C7)
PENALTY_MISS_PER_M = 20.0  # per metre outside the arrival radius at a UAV's last slot (eqn:4.31)


def snapshot(env: SecureUavEnv) -> Snapshot:
    """A restorable copy of ``env``'s state (references only; see the module docstring)."""
    return dict(env.__dict__)


def restore(env: SecureUavEnv, snap: Snapshot) -> None:
    """Put ``env`` back into the state of ``snap``."""
    env.__dict__.update(snap)


@dataclass
class Outcome:
    """What a flown plan achieved and whether it kept the constraints."""

    fst: float                 # R^sum (eqn:4.21), Mbit
    violations: int            # acceleration (C7) + separation (C3) flags over all slots and UAVs
    miss_m: np.ndarray         # (A,) metres outside the arrival radius at each UAV's last slot, 0 = arrived
    slots: int

    @property
    def feasible(self) -> bool:
        return self.violations == 0 and not bool((self.miss_m > 0).any())

    @property
    def score(self) -> float:
        """FST for a feasible plan; below every feasible plan otherwise, graded by how far off it is."""
        if self.feasible:
            return self.fst
        return self.fst - INFEASIBLE - PENALTY_VIOLATION * self.violations - PENALTY_MISS_PER_M * float(
            self.miss_m.sum())


class Tally:
    """Accumulates an :class:`Outcome` slot by slot from the env's :class:`~uavsec.env.SlotRecord`."""

    def __init__(self, env: SecureUavEnv, fst: float = 0.0, violations: int = 0,
                 miss_m: np.ndarray | None = None):
        self.env = env
        self.fst, self.violations = fst, violations
        self.miss_m = np.zeros(env.num_agents) if miss_m is None else miss_m.copy()

    def add(self, rec: SlotRecord) -> None:
        """Count slot ``rec``: R^ins (eqn:4.20), C3/C7 flags, and the miss distance of a UAV that finished."""
        self.fst += rec.fst
        self.violations += int(rec.accel_violation.sum()) + int(rec.distance_violation.sum())
        if rec.finished.any():
            radius = self.env.s.arrival_radius
            dist = np.asarray(self.env.dist_end, float)
            self.miss_m = np.where(rec.finished, np.maximum(dist - radius, 0.0), self.miss_m)

    def outcome(self) -> Outcome:
        return Outcome(self.fst, self.violations, self.miss_m.copy(), int(self.env.slot))


def fly_commands(env: SecureUavEnv, commands: np.ndarray, tally: Tally,
                 snapshots: list[Snapshot] | None = None) -> Outcome:
    """Fly ``commands[n - 1]`` (A, 3 = speed, heading, power) from the env's current slot to the end.

    ``snapshots`` (optional) receives the state before each slot flown, indexed by slot - 1.
    """
    while not env.episode_over and env.slot < commands.shape[0]:
        if snapshots is not None:
            snapshots[env.slot] = snapshot(env)
        cmd = commands[env.slot]
        _, rec = env.step(cmd[:, 0], cmd[:, 1], cmd[:, 2])
        tally.add(rec)
    return tally.outcome()
