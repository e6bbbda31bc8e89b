"""Who each D served, and how close it came to the users it did not (issue 25's latch diagnosis).

For a logged episode (a run's ``eval/episode.mcap``, an optimised plan's ``episode.mcap``, or the run or
evaluation folder that holds one), per
cluster: the D's highest Jain index and the slot its latch closed (eqn:4.17), then per user its
cumulative secrecy throughput (eqn:4.12), the slots it was scheduled (eqn:4.19), the D's closest
horizontal approach (m, slot), the secrecy rate there and at best, and E's distance then.

    .venv/bin/python examples/user_service.py figures/run6/data/sctpd-s0 figures/paper5/data/optimised

A path without a logged episode is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from uavsec.runfiles.export import episode_tables
from uavsec.runfiles.folder import resolve_episode

from _cli import print_tables  # examples/_cli.py: the scripts' shared output and error line


def user_service(episode: str | Path) -> pd.DataFrame:
    """One row per user of the logged episode (an ``episode.mcap``, or a folder holding one; the columns of
    this module's docstring)."""
    mcap = resolve_episode(episode)[0] if Path(episode).is_dir() else episode
    tables = episode_tables(mcap)
    users, uavs = tables["user_slots"], tables["uav_slots"]
    eve = uavs[uavs.uav == "E"].set_index("slot")
    rows = []
    for user, u in users.groupby("user"):
        u = u.set_index("slot")
        d = uavs[uavs.uav == u.cluster.iloc[0]].set_index("slot")          # a cluster is named by its D
        slots = u.index.intersection(d.index)
        gap = np.hypot(u.x[slots] - d.x[slots], u.y[slots] - d.y[slots])
        near = gap.idxmin()
        latched = d.fairness_met.astype(bool)
        rows.append({
            "user": user, "D": d.uav.iloc[0], "x": u.x.iloc[0], "y": u.y.iloc[0],
            "cum_mbit": u.cum_secrecy_mbit.iloc[-1], "scheduled_slots": int(u.scheduled.sum()),
            "closest_m": gap.min(), "closest_slot": near, "rate_there": u.secrecy_rate_mbps[near],
            "best_rate": u.secrecy_rate_mbps.max(),
            "eve_m_then": float(np.hypot(u.x[near] - eve.x[near], u.y[near] - eve.y[near])),
            "max_jain": d.fairness_index.max(), "latched_from": latched.idxmax() if latched.any() else None,
        })
    return pd.DataFrame(rows).sort_values(["D", "user"])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("episodes", nargs="+", metavar="EPISODE",
                    help="an episode.mcap, or a run or evaluation folder holding one")
    return print_tables(ap.parse_args(argv).episodes, user_service, 2)


if __name__ == "__main__":
    sys.exit(main())
