"""Side-by-side of the outside (TorchRL) MADDPG and uavsec's own learner (issue 15).

    python examples/plot_outside_maddpg.py --outside /tmp/outside_maddpg --uavsec /tmp/pz_uavsec_run \
        --out docs/img/outside_maddpg.png --csv docs/data/outside_maddpg_curves.csv

``--outside``: the folder written by examples/outside_maddpg.py (curve.csv,
eval_trajectory.csv, summary.json). ``--uavsec``: a run of ``uavsec train``
(metrics.csv) evaluated with ``uavsec eval --bench sctpd --run RUN``
(RUN/eval/episode.mcap); repeatable, ``RUN=LABEL`` names it. One figure: FST and average speed per training episode
for both learners, and each learner's evaluated (noise-free) trajectory on the
default scenario. ``--csv`` writes both learning curves in one long table.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from uavsec.config import load_config  # noqa: E402
from uavsec.runfiles.export import episode_tables  # noqa: E402
from uavsec.model.scenario import build_scenario  # noqa: E402

CURVE_KEYS = ("episode", "slots", "avg_cum_reward", "fst_mbit", "total_secrecy_mbit", "avg_fairness", "avg_speed")
COLOURS = {"D1": "tab:blue", "D2": "tab:orange", "J": "tab:green"}


def rolling(y: pd.Series, k: int = 5) -> pd.Series:
    return y.rolling(k, min_periods=1).mean()


def trajectory_panel(ax, traj: pd.DataFrame, scenario, title: str) -> None:
    ax.scatter(scenario.users[:, 0], scenario.users[:, 1], marker="^", c="k", s=22, label="users")
    ax.plot([scenario.eve_start[0], scenario.eve_end[0]], [scenario.eve_start[1], scenario.eve_end[1]], "r:",
            lw=1.2, label="E path")
    for uav, g in traj[traj["uav"].isin(list(COLOURS))].groupby("uav", sort=False):  # E is drawn as its path
        g = g.sort_values("slot")
        ax.plot(g["x"], g["y"], "-", lw=1.4, color=COLOURS.get(uav), label=uav)
        ax.plot(g["x"].iloc[0], g["y"].iloc[0], "o", color=COLOURS.get(uav), ms=5)
        ax.plot(g["x"].iloc[-1], g["y"].iloc[-1], "s", color=COLOURS.get(uav), ms=5)
    ends = np.vstack([scenario.uav_end, scenario.jammer_end[None]])
    ax.scatter(ends[:, 0], ends[:, 1], marker="x", c="grey", s=40, label="end points")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=6, loc="best")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--outside", type=Path, required=True)
    ap.add_argument("--uavsec", action="append", required=True, metavar="RUN[=LABEL]",
                    help="an evaluated uavsec run (repeatable); LABEL names it in the figure")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--csv", type=Path)
    args = ap.parse_args(argv)

    cfg = load_config(None, [])
    scenario = build_scenario(cfg)
    out_sum = json.loads((args.outside / "summary.json").read_text())
    learners = [("TorchRL MADDPG (outside)", pd.read_csv(args.outside / "curve.csv"),
                 pd.read_csv(args.outside / "eval_trajectory.csv").rename(columns={"agent": "uav"}), out_sum["eval"])]
    for item in args.uavsec:
        run, _, label = item.partition("=")
        run = Path(run)
        traj = episode_tables(run / "eval" / "episode.mcap")["uav_slots"]
        learners.append((label or "uavsec MADDPG", pd.read_csv(run / "metrics.csv"), traj[traj["slot"] > 0],
                         json.loads((run / "eval" / "summary.json").read_text())))

    cols = max(2, len(learners))
    fig = plt.figure(figsize=(4.6 * cols, 8.8))
    grid = fig.add_gridspec(2, 2 * cols)
    top = [fig.add_subplot(grid[0, :cols]), fig.add_subplot(grid[0, cols:])]
    colours = ["tab:purple", "tab:cyan", "tab:olive", "tab:brown"]
    for key, ax, label in (("fst_mbit", top[0], "FST R^sum (Mbit)"), ("avg_speed", top[1], "average speed (m/s)")):
        for (name, curve, _, _), c in zip(learners, colours):
            ax.plot(curve["episode"], curve[key], color=c, alpha=0.3, lw=0.8)
            ax.plot(curve["episode"], rolling(curve[key]), color=c, lw=1.8, label=f"{name} (5-ep. mean)")
        ax.set_xlabel("training episode")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for j, (name, curve, traj, ev) in enumerate(learners):
        ax = fig.add_subplot(grid[1, 2 * j: 2 * j + 2])
        trajectory_panel(ax, traj, scenario, f"{name}, {len(curve)} ep.\neval: FST {ev['fst_mbit']:.0f} Mbit, "
                                             f"{ev['avg_speed']:.1f} m/s, {ev['slots']} slots")
    fig.suptitle("Outside MADDPG (TorchRL) vs uavsec's learner on the default scenario (seed 0)", fontsize=11)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")
    if args.csv:
        tables = [curve[list(CURVE_KEYS)].assign(learner=name) for name, curve, _, _ in learners]
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        pd.concat(tables)[["learner", *CURVE_KEYS]].to_csv(args.csv, index=False, float_format="%.4f")
        print(f"wrote {args.csv}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
