"""How fast each D flies, whom it schedules and how the served user's rate rises and falls (Figs. 7-8).

For each logged episode (a run's ``eval/episode.mcap``, or the run or evaluation folder holding one;
default: Run 4's five SCTPD evaluations, ``figures/paper5/data/sctpd-s{0..4}``), the measurements of
docs/reproduction.md's rows 7a-8d ("Figs. 3-10 against the paper's text"), per D:

- speed (Figs. 7a, 7b): the median speed per distance bin to the nearest user of the D's cluster still
  below R_max (``scenario.r_max`` of the run's configuration, the threshold of the fairness factor,
  eqn:4.18), Spearman(speed, that distance), the share of slots at 15 m/s or more and the longest such
  burst, over the D's touring slots; then its slots near home;
- schedule (Figs. 8a, 8b): the blocks of the scheduled user (eqn:4.19) and their order, per user the
  slots scheduled at a positive rate and its final secrecy throughput, and the least-served user's
  closest approach and best rate;
- service runs (Figs. 8c, 8d): where the scheduled user's secrecy rate (eqn:4.11) peaks within each run
  of slots serving one user, against the D's closest approach to that user.

Only the slots where the D flies count (a scheduled user logged, slot 1 on); a slot's position is the
midpoint of the D's positions at the slot's start and end; distances are horizontal. Nothing is trained,
flown or written.

    .venv/bin/python examples/speed_schedule.py
    .venv/bin/python examples/speed_schedule.py figures/paper5/data/sctpd-s4/eval/episode.mcap

A path without a logged episode is one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from uavsec.runfiles.export import episode_tables
from uavsec.runfiles.folder import resolve_episode

from _cli import consecutive_runs, format_runs, one_line_errors  # examples/_cli.py: what the scripts share

RUN4 = Path(__file__).resolve().parents[1] / "figures" / "paper5" / "data"
DEFAULT_EPISODES = [RUN4 / f"sctpd-s{seed}" for seed in range(5)]
RAMP_SLOTS = 3          # slots 1-3: from rest, a_max = 5 m/s^2 (C7) caps slot n's speed at 5n m/s
HOME_RADIUS_M = 30.0    # "home": within this distance of the D's start point (its end point in Run 4)
FAST_MPS = 15.0         # a "fast" slot: at least this speed (the paper: about 16 m/s far from the users)
SERVICE_MIN_RATE = 0.1  # Mbit/s: a service run's slots have a rate above this ...
SERVICE_MIN_SLOTS = 3   # ... and there are at least this many, consecutive, with one scheduled user
BINS = (0.0, 20.0, 50.0, 100.0, np.inf)   # m, distance to the nearest unserved user of the cluster
BIN_NAMES = ("<20", "20-50", "50-100", ">=100")


class Episode(NamedTuple):
    """A logged episode's tables (``uavsec.runfiles.export.episode_tables``) and its run's R_max."""

    name: str
    uav_slots: pd.DataFrame
    user_slots: pd.DataFrame
    r_max: float          # Mbit, scenario.r_max (eqn:4.18)


class DFlight(NamedTuple):
    """One D's flying slots and its cluster's users."""

    slots: pd.DataFrame       # index slot; speed, power_w, scheduled_user, secrecy_rate_mbps, d_unserved,
    #                           d_sched (m, to the scheduled user), fac_sched (its eqn:4.18 factor), home_m
    dist: pd.DataFrame        # index slot, one column per user of the cluster: horizontal distance (m)
    user_rate: pd.DataFrame   # index slot (all logged), one column per user: the rate it could get (eqn:4.11)
    cum_mbit: pd.Series       # per user: secrecy throughput at the episode's end (eqn:4.12)


def episode_name(mcap: Path) -> str:
    """The run folder's name for ``RUN/eval/episode.mcap``, else the folder holding the log."""
    folder = mcap.resolve().parent
    return folder.parent.name if folder.name == "eval" else folder.name


def load_episode(path: str | Path) -> Episode:
    """The episode of ``path``: an episode.mcap, or a run or evaluation folder (``resolve_episode``)."""
    path = Path(path)
    if path.is_file():                      # read it first: a file that is no episode log is said so
        mcap, tables = path, episode_tables(path)
        cfg = resolve_episode(path.parent)[1]
    else:
        mcap, cfg = resolve_episode(path)
        tables = episode_tables(mcap)
    return Episode(episode_name(mcap), tables["uav_slots"], tables["user_slots"], cfg.scenario.r_max)


def spearman(a: pd.Series, b: pd.Series) -> float:
    """Spearman's rank correlation of two aligned series (NaN pairs dropped)."""
    ok = a.notna() & b.notna()
    return float(spearmanr(a[ok], b[ok]).statistic) if ok.sum() >= 3 else float("nan")


def d_flight(ep: Episode, d: str) -> DFlight:
    """D ``d``'s flying slots (a scheduled user logged, slot >= 1), with the distances of this module's
    docstring. A user is unserved in slot n while its secrecy throughput after slot n-1 is below R_max,
    i.e. while its fairness factor tanh((R_max - R_cum) k_gp / 2) (eqn:4.18) is still positive."""
    uav = ep.uav_slots[ep.uav_slots.uav == d].set_index("slot").sort_index()
    mid_x, mid_y = (uav.x + uav.x.shift(1)) / 2, (uav.y + uav.y.shift(1)) / 2
    users = ep.user_slots[ep.user_slots.cluster == d]               # a cluster is named by its D
    ux, uy = users.groupby("user").x.first(), users.groupby("user").y.first()

    def table(col: str) -> pd.DataFrame:       # index slot, one column per user
        return users.pivot(index="slot", columns="user", values=col)

    cum_before = table("cum_secrecy_mbit").shift(1).fillna(0.0)
    factor = table("fairness_factor")
    slots = uav[(uav.index >= 1) & (uav.scheduled_user != "")].copy()
    n = slots.index
    dist = pd.DataFrame({u: np.hypot(mid_x[n] - ux[u], mid_y[n] - uy[u]) for u in ux.index}, index=n)
    slots["d_unserved"] = dist.where(cum_before.loc[n] < ep.r_max).min(axis=1)   # NaN once all have R_max
    slots["d_sched"] = [dist.at[k, u] for k, u in zip(n, slots.scheduled_user)]
    slots["fac_sched"] = [factor.at[k, u] for k, u in zip(n, slots.scheduled_user)]
    slots["home_m"] = np.hypot(mid_x[n] - uav.x.iloc[0], mid_y[n] - uav.y.iloc[0])
    return DFlight(slots, dist, table("secrecy_rate_mbps"), table("cum_secrecy_mbit").iloc[-1])


def homing(slots: pd.DataFrame) -> pd.Series:
    """True from the slot the D enters :data:`HOME_RADIUS_M` of home for good to its last flying slot."""
    near = slots.home_m <= HOME_RADIUS_M
    return near.iloc[::-1].cummin().iloc[::-1]


def touring(slots: pd.DataFrame) -> pd.DataFrame:
    """The touring slots: after the a_max ramp from rest, before the final stay near home."""
    return slots[(slots.index > RAMP_SLOTS) & ~homing(slots)]


def runs_of(mask: pd.Series) -> list[pd.Index]:
    """The maximal runs of consecutive slots where ``mask`` (indexed by slot) is true."""
    return [pd.Index(run) for run in consecutive_runs(mask.index[mask.to_numpy()])]


def speed_row(f: DFlight) -> dict:
    """Figs. 7a/7b: the D's speed against the distance to its nearest unserved user, over touring slots."""
    tour = touring(f.slots)
    bins = pd.cut(tour.d_unserved, BINS, right=False, labels=BIN_NAMES)
    by_bin = tour.speed.groupby(bins, observed=False)
    fast = runs_of(tour.speed >= FAST_MPS)
    home = f.slots[homing(f.slots)]
    row = {"touring": format_runs([tour.index[[0, -1]]], ",") if len(tour) else "-", "n": len(tour)}
    row |= {f"v{b}": v for b, v in by_bin.median().items()} | {f"n{b}": k for b, k in by_bin.size().items()}
    return row | {"rho": spearman(tour.d_unserved, tour.speed), "fast%": 100 * (tour.speed >= FAST_MPS).mean(),
                  "burst": max(map(len, fast), default=0), "top": tour.speed.max(), "fast_slots": format_runs(fast, ","),
                  "home_n": len(home), "home_v": home.speed.median()}


def blocks(slots: pd.DataFrame) -> list[pd.DataFrame]:
    """Maximal runs of flying slots with the same scheduled user (eqn:4.19's arg max)."""
    key = (slots.scheduled_user != slots.scheduled_user.shift()).cumsum()
    return [g for _, g in slots.groupby(key)]


def user_schedule(f: DFlight) -> pd.DataFrame:
    """Per user of the cluster (index U1, U2, ...): the flying slots it was scheduled (eqn:4.19) at a positive
    rate and at rate 0, and its secrecy throughput at the episode's end (Mbit)."""
    users = sorted(f.cum_mbit.index, key=lambda u: int(u.lstrip("U")))
    served = f.slots.secrecy_rate_mbps > 0
    mine = {u: f.slots.scheduled_user == u for u in users}
    return pd.DataFrame({"positive": [int((mine[u] & served).sum()) for u in users],
                         "at_zero": [int((mine[u] & ~served).sum()) for u in users],
                         "mbit": f.cum_mbit[users].to_numpy()}, index=users)


def schedule_row(f: DFlight) -> dict:
    """Figs. 8a/8b: the visiting order (the blocks' users), per user (slots scheduled at a positive rate,
    + at rate 0 / final Mbit), and the least-served user's closest approach and best rate."""
    per_user = user_schedule(f)
    least = per_user.mbit.idxmin()
    bl = blocks(f.slots)
    return {"slots": len(f.slots), "blocks": len(bl), "zero_rate": int(per_user.at_zero.sum()),
            "least": least, "least_closest_m": f.dist[least].min(), "least_best_rate": f.user_rate[least].max(),
            "per_user": ", ".join(f"{r.Index}:{r.positive}" + (f"(+{r.at_zero} at 0)" if r.at_zero else "")
                                  + f"/{r.mbit:.1f}" for r in per_user.itertuples()),
            "order": "-".join(g.scheduled_user.iloc[0] for g in bl)}


def service_runs(f: DFlight) -> pd.DataFrame:
    """Figs. 8c/8d: one row per service run (:data:`SERVICE_MIN_SLOTS` or more consecutive slots with one
    scheduled user at a rate above :data:`SERVICE_MIN_RATE`): where the rate (eqn:4.11) peaks, the D's
    closest approach to the served user, and Spearman(rate, distance to the served user) within the run."""
    s = f.slots
    rows = []
    for user in s.scheduled_user.unique():
        for run in runs_of((s.scheduled_user == user) & (s.secrecy_rate_mbps > SERVICE_MIN_RATE)):
            if len(run) < SERVICE_MIN_SLOTS:
                continue
            g = s.loc[run]
            peak, closest = g.secrecy_rate_mbps.idxmax(), g.d_sched.idxmin()
            where = "start" if peak == run[0] else "end" if peak == run[-1] else "interior"
            rows.append({"user": user, "first": run[0], "last": run[-1], "peak": where, "peak_slot": peak,
                         "closest_slot": closest, "peak_at_closest": abs(peak - closest) <= 1,
                         "rho": spearman(g.d_sched, g.secrecy_rate_mbps),
                         "fac_first": g.fac_sched.iloc[0], "fac_last": g.fac_sched.iloc[-1]})
    columns = ["user", "first", "last", "peak", "peak_slot", "closest_slot", "peak_at_closest", "rho",
               "fac_first", "fac_last"]
    return pd.DataFrame(rows, columns=columns).sort_values("first", ignore_index=True)


def service_row(f: DFlight) -> dict:
    """Per D: its service runs counted by where the rate peaks, and the median within-run Spearman."""
    runs = service_runs(f)
    low = runs_of(f.slots.secrecy_rate_mbps < SERVICE_MIN_RATE)
    return {"runs": len(runs), "interior": int((runs.peak == "interior").sum()),
            "start": int((runs.peak == "start").sum()), "end": int((runs.peak == "end").sum()),
            "at_closest": int(runs.peak_at_closest.sum()), "rho_med": runs.rho.median(),
            f"slots<{SERVICE_MIN_RATE}": sum(map(len, low)), "low_slots": format_runs(low, ",")}


def tables(episodes: Sequence[Episode]) -> dict[str, pd.DataFrame]:
    """The three tables (``speed``, ``schedule``, ``service``), one row per episode and D."""
    out: dict[str, list[dict]] = {"speed": [], "schedule": [], "service": []}
    for ep in episodes:
        for d in sorted(ep.user_slots.cluster.unique()):
            f = d_flight(ep, d)
            for name, row in (("speed", speed_row), ("schedule", schedule_row), ("service", service_row)):
                out[name].append({"episode": ep.name, "D": d} | row(f))
    return {name: pd.DataFrame(rows) for name, rows in out.items()}


def print_report(t: dict[str, pd.DataFrame]) -> None:
    """The three :func:`tables`, then the service runs counted over all episodes."""
    print(f"== Figs. 7a/7b: speed (m/s) by distance (m) to the nearest unserved user, touring slots "
          f"(fast: >= {FAST_MPS:g} m/s; home: within {HOME_RADIUS_M:g} m of home to the end)")
    print(t["speed"].round(2).to_string(index=False))
    print("\n== Figs. 8a/8b: schedule (per user: slots scheduled at a positive rate (+ at rate 0) / final Mbit; "
          "the least-served user's closest approach, m, and best rate, Mbit/s)")
    print(t["schedule"].round(1).to_string(index=False))
    print(f"\n== Figs. 8c/8d: service runs (>= {SERVICE_MIN_SLOTS} slots, one user, rate > {SERVICE_MIN_RATE} "
          "Mbit/s): where the rate peaks; at_closest: within a slot of the closest approach")
    service = t["service"]
    print(service.round(2).to_string(index=False))
    total = service.groupby("D")[["runs", "interior", "start", "end", "at_closest"]].sum()
    print("all episodes:", "; ".join(f"{d}: peak inside {r.interior} of {r.runs} runs, within a slot of the "
                                     f"closest approach in {r.at_closest}" for d, r in total.iterrows()))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("episodes", nargs="*", metavar="EPISODE_OR_RUN",
                    help="an episode.mcap, or a run or evaluation folder holding one "
                         "(default: Run 4's SCTPD evaluations, figures/paper5/data/sctpd-s0..s4)")
    args = ap.parse_args(argv)
    pd.set_option("display.width", 250)
    return one_line_errors(lambda: print_report(tables([load_episode(p) for p in (args.episodes or DEFAULT_EPISODES)])))


if __name__ == "__main__":
    sys.exit(main())
