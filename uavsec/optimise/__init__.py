"""An open-loop reference: speed, heading and power of every UAV optimised over the whole episode.

The optimiser knows everything the model fixes in advance (E's straight line, the users, the
deterministic physics) and searches on :class:`~uavsec.env.SecureUavEnv` itself, so no second
physics can drift from the one the learned schemes meet. It writes a plan CSV that
``uavsec eval --plan`` flies and logs like any other plan. See ``docs/optimise.md``.

- :mod:`.rollout`: snapshots of the env, flying a command table, the feasibility-first score;
- :mod:`.controller`: the plan family (station schedules) and its constraint-keeping controller;
- :mod:`.search`: cross-entropy search over the schedules, then per-slot power descent.
"""
from __future__ import annotations

from .rollout import Outcome, restore, snapshot
from .search import BUDGETS, OptimiseResult, OptimiseSettings, optimise_plan, plan_frame

__all__ = ["BUDGETS", "OptimiseResult", "OptimiseSettings", "Outcome", "optimise_plan", "plan_frame",
           "restore", "snapshot"]
