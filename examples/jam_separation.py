"""What J's separation violations buy it: the FST rate J would give up by keeping D = 50 m (issue 25).

For each run or evaluation folder with a logged episode, every slot in which J is closer than D to E
or to a D (C3) is taken as the environment logged it (the D positions, powers, schedule and fairness
factors), and J is moved to the best point at least D from every node within ``--reach`` metres of its
logged position (or just far enough to leave the disc it is in, when that is further), with the best power in [0, P_J^max] (C9). The FST rate (eqn:4.20: each D's secrecy
rate, eqn:4.11, times its user's fairness factor; Ben1: the plain secrecy rate) at the logged point
minus the best allowed one is what keeping the distance would have cost in that slot. J's reward
weighs it by kappa_th (eqn:4.32, per Mbit: kappa_th * rate * delta_t) against the kappa_L of one
violating slot (conDis). Where kappa_th times the loss exceeds |kappa_L|, the paper's reward pays J to
break C3. The schedule is held fixed, as in the jamming-gain map (uavsec/plots/jamgain.py).

    .venv/bin/python examples/jam_separation.py figures/run7/data/sctpd-s0 figures/run7/data/sctpd-s1

A folder without a logged episode is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np
import pandas as pd

from uavsec.model.channel import ChannelParams
from uavsec.model.kinematics import horizontal_distances
from uavsec.plots.jamgain import POWER_LEVELS, SlotState, allowed, slot_states, sum_secrecy
from uavsec.runfiles.export import episode_tables
from uavsec.runfiles.folder import resolve_episode

from _cli import print_tables  # examples/_cli.py: the scripts' shared output and error line

REACH_M = 20.0   # v_max * delta_t: where J could have been instead, in one slot
STEP_M = 1.0


def _scheduled_users(user: pd.DataFrame, st: SlotState) -> pd.DataFrame:
    """Each D's scheduled user's logged row of the slot (fairness factor, secrecy rate); zeros for a D
    that schedules none."""
    rows = user[user["slot"] == st.slot].set_index("user")[["fairness_factor", "secrecy_rate_mbps"]]
    return rows.reindex([f"U{u + 1}" if u >= 0 else "-" for u in st.scheduled]).fillna(0.0)


def _disc(centre: np.ndarray, reach: float) -> np.ndarray:
    """Grid points within ``reach`` of ``centre``."""
    xs = np.arange(-reach, reach + 1e-9, STEP_M)
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    return centre + pts[np.hypot(pts[:, 0], pts[:, 1]) <= reach]


def violation_costs(run_dir: str, reach: float = REACH_M) -> pd.DataFrame:
    """One row per slot in which J breaks C3: J's distance to E and to the nearest D, the FST rate as the
    environment logged it (a check on the recomputation), at J's logged point and at the best allowed one
    nearby (Mbit/s), and the loss weighed as J's reward."""
    mcap, cfg = resolve_episode(run_dir)
    tables = episode_tables(mcap)
    states = slot_states(tables["uav_slots"], tables["user_slots"])
    s, r = cfg.scenario, cfg.rewards
    chan = ChannelParams.from_config(s)
    powers = np.linspace(0.0, s.jammer_max_power, POWER_LEVELS)
    rows = []
    for st in states.values():
        if st.j_pos is None or allowed(st, st.j_pos[None], s.min_distance)[0]:
            continue
        served = _scheduled_users(tables["user_slots"], st)
        # FST weights (eqn:4.20): the scheduled users' fairness factors; Ben1's reward takes the plain rate
        w = served["fairness_factor"].to_numpy() if cfg.fair_scheduling else np.ones(len(served))
        logged = float(sum_secrecy(st, chan, st.j_pos[None], np.array([st.j_power]), w)[0, 0])
        dist = horizontal_distances(st.j_pos[None], np.vstack([st.d_pos, st.eve[None]]))[0]  # to D1..DM, E
        pts = _disc(st.j_pos, max(reach, s.min_distance - dist.min() + 2 * STEP_M))  # at least out of the disc
        pts = pts[allowed(st, pts, s.min_distance)]
        best = float(sum_secrecy(st, chan, pts, powers, w).max()) if len(pts) else float("nan")
        loss = logged - best
        rows.append({"slot": st.slot, "to_E_m": float(dist[-1]), "to_D_m": float(dist[:-1].min()),
                     "fst_rate_env": float((served["secrecy_rate_mbps"].to_numpy() * w).sum()),
                     "fst_rate_logged": logged, "fst_rate_allowed": best, "loss_mbps": loss,
                     "reward_loss": r.kappa_th * loss * s.slot_s, "kappa_L": r.kappa_l})
    return pd.DataFrame(rows, columns=["slot", "to_E_m", "to_D_m", "fst_rate_env", "fst_rate_logged", "fst_rate_allowed",
                                       "loss_mbps", "reward_loss", "kappa_L"])


def summary(run_dir: str, reach: float = REACH_M) -> pd.DataFrame:
    """One row: the violating slots, in how many of them keeping D would cost J more reward than
    |kappa_L|, the median loss and J's closest approach to E (NaN where J never breaks C3)."""
    t = violation_costs(run_dir, reach)
    return pd.DataFrame([{"violating_slots": len(t), "violation_pays": int((t["reward_loss"] > -t["kappa_L"]).sum()),
                          "median_loss_mbps": t["loss_mbps"].median(), "median_reward_loss": t["reward_loss"].median(),
                          "kappa_L": t["kappa_L"].max(), "closest_to_E_m": t["to_E_m"].min()}])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", metavar="FOLDER",
                    help="a run or evaluation folder with a logged episode (as `uavsec latch --episode` takes)")
    ap.add_argument("--reach", type=float, default=REACH_M,
                    help=f"metres around J's logged point searched for an allowed one (default {REACH_M:g})")
    ap.add_argument("--slots", action="store_true", help="one row per violating slot instead of the summary")
    args = ap.parse_args(argv)
    table_of = violation_costs if args.slots else summary
    return print_tables(args.folders, lambda folder: table_of(folder, args.reach), 2)


if __name__ == "__main__":
    sys.exit(main())
