"""What each UAV's return is made of: a logged episode flown again, its reward summed per term (issue 25).

For each run or evaluation folder (as `uavsec latch --episode` takes), the logged commands are flown
again in the run's configuration and every agent's unscaled reward r_i[n] (eqn:4.35) is summed over
its flying slots, term by term: energy r_ec (eqn:4.27), return r_rd (eqn:4.30), arrival r_ar
(eqn:4.31), secrecy r_sec (eqn:4.32), acceleration r_A and separation r_L, with the slots spent in
return mode (xi_rd, eqn:4.28) and the FST. It answers whether the reward prefers one flight to
another, e.g. a learned policy to a plan that latches both clusters.

    .venv/bin/python examples/reward_terms.py figures/paper5/data/optimised figures/run5/data/sctpd-s0
    .venv/bin/python examples/reward_terms.py figures/paper5/data/optimised --set scenario.e_0=1000.0

A folder without a logged episode is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np
import pandas as pd

from uavsec.config import with_sets
from uavsec.env.core import SecureUavEnv
from uavsec.model.scenario import build_scenario
from uavsec.runfiles.folder import resolve_episode
from uavsec.stages.latch import episode_plan
from uavsec.stages.metrics import run_episode
from uavsec.stages.plan_csv import plan_policy

from _cli import print_tables  # examples/_cli.py: the scripts' shared output and error line

TERMS = ("energy", "return_dist", "arrival", "secrecy", "accel", "distance")


def reward_terms_of(run_dir: str, sets: Sequence[str] = ()) -> pd.DataFrame:
    """One row per agent: each reward term summed over the slots it flew, its return and return-mode slots;
    ``sets`` (``section.key=value``) change the run's configuration first, e.g. ``scenario.e_0=1000.0`` to
    score the same flight under another return reserve."""
    mcap, cfg = resolve_episode(run_dir)
    cfg = with_sets(cfg, tuple(sets))
    plan = episode_plan(mcap, cfg)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    records = run_episode(env, plan_policy(plan), max_slots=plan.num_slots)
    acting = np.array([r.acting for r in records])                                   # (N, A)
    sums = {t: (np.array([getattr(r.terms, t) for r in records]) * acting).sum(0) for t in TERMS}
    # xi_rd is not in the slot record; r_rd (eqn:4.30) is nonzero exactly when it is 1, since its
    # kappa_rd2 / (1 + kappa_rd3 d) part is > 0 and cancels kappa_rd1 Delta d only by coincidence
    returning = np.array([r.terms.return_dist != 0 for r in records]) & acting
    table = pd.DataFrame({"agent": env.agents, **sums, "total": np.sum([r.reward for r in records], axis=0),
                          "return_slots": returning.sum(0), "slots": acting.sum(0)})
    table["fst_mbit"] = sum(r.fst for r in records)
    return table


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", metavar="FOLDER",
                    help="a run or evaluation folder with a logged episode (as `uavsec latch --episode` takes)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="change the run's configuration before scoring (repeatable), e.g. scenario.e_0=1000.0")
    args = ap.parse_args(argv)
    return print_tables(args.folders, lambda folder: reward_terms_of(folder, args.sets), 1)


if __name__ == "__main__":
    sys.exit(main())
