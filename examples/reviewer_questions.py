"""The three measurements of docs/reproduction.md's "Questions a reviewer would ask", from the committed data.

Every number comes from the committed evaluations of a data folder (default ``figures/paper5/data``, Run 4:
a sweep folder whose every done trial has ``eval/``, plus the references ``tour``, ``tour_ben2`` and
``optimised``; ``figures/data``, a runs folder of the default scenario, works too): each logged episode
(``episode.mcap``) is flown again from its logged commands (:func:`uavsec.stages.latch.episode_plan`, as
``uavsec latch --episode`` does), in its run's configuration and clustering. Nothing is trained or written.

    .venv/bin/python examples/reviewer_questions.py zero-rate [--data DIR ...]
    .venv/bin/python examples/reviewer_questions.py energy    [--data DIR ...]   (default: both folders above)
    .venv/bin/python examples/reviewer_questions.py ben1-sign [--data DIR ...]

- ``zero-rate`` (Q1, eqn:4.19): every D that schedules a user at secrecy rate 0 while it flies; the run's
  powers, the factor x rate products (eqn:4.18 x eqn:4.11) of its users with a rate, and what the D's power
  costs the other D: that D's scheduled users' secrecy throughput in those slots as flown and with this D
  silent (the logged flight again with its power 0 there; the logged schedule, rates from the environment).
- ``energy`` (Q2, C1 = p1b, E_i[N] >= 0; docs/equations.md): E[N] of every UAV, the energy it had before
  its last slot and that slot's propulsion energy (eqn:4.14, eqn:4.15); then each episode flown with C1 kept:
  a UAV is set inactive before the slot that would take its energy below 0 (the environment's own rule of
  Algorithm 1 unchanged otherwise), with its FST (eqn:4.21), E[N] and distance from home.
- ``ben1-sign`` (Q3, eqn:4.18, eqn:4.21): with ``scenario.k_gp`` or ``scenario.r_max`` changed, (a) Ben1's
  committed policies evaluated again in memory (deterministic actors, as ``uavsec eval --bench ben1`` on a
  copy of the run with that line of config.toml edited: no training; a changed R_max also changes what the
  actors observe, Rcum / R_max), and (b) the FST of every logged evaluation (Ben1, SCTPD, Ben2) flown again
  under the changed value: the same flight, scored again, the fair scheduler re-deciding by the new factors.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
import pandas as pd

from uavsec.config import SCHEMES, Config, with_overrides
from uavsec.env.core import SecureUavEnv, SlotRecord
from uavsec.errors import InputFileError
from uavsec.model.scenario import Scenario
from uavsec.runfiles.discovery import REFERENCES, find_runs
from uavsec.runfiles.folder import EvalFiles, RunFiles, display, load_run_config, load_run_scenario, resolve_episode
from uavsec.stages.bench import learned_policy, reference_run
from uavsec.stages.latch import episode_plan
from uavsec.stages.metrics import episode_metrics, run_episode
from uavsec.stages.plan_csv import Plan, plan_policy

from _cli import consecutive_runs, format_runs, one_line_errors  # examples/_cli.py: what the scripts share

REPO = Path(__file__).resolve().parents[1]
RUN4 = REPO / "figures" / "paper5" / "data"
DEFAULT_SCENARIO = REPO / "figures" / "data"
GRID: dict[str, tuple[float, ...]] = {"k_gp": (0.01, 0.02, 0.05, 0.1, 0.2), "r_max": (300.0, 450.0, 600.0, 900.0)}


class Episode(NamedTuple):   # not a dataclass: conftest.module_from_file does not register the module
    """A committed evaluation: its name, configuration, clustering, logged commands and run folder (learned)."""

    name: str
    cfg: Config
    scenario: Scenario
    plan: Plan
    run: Path | None   # the run folder whose policy.pt flew it; None for a reference

    def fly(self, plan: Plan | None = None, cfg: Config | None = None) -> tuple[SecureUavEnv, list[SlotRecord]]:
        """The slot records of ``plan`` (default: the logged commands) in a fresh environment of ``cfg``."""
        env = SecureUavEnv(cfg or self.cfg, self.scenario)
        plan = plan or self.plan
        return env, run_episode(env, plan_policy(plan), max_slots=plan.num_slots)


def episodes(data: str | Path, learned_only: bool = False) -> list[Episode]:
    """The evaluated learned runs of ``data`` (a sweep folder: every done trial), then its references."""
    data = Path(data)
    if not data.is_dir():
        raise InputFileError(f"{data}: not a folder (expected a sweep or runs folder such as figures/paper5/data)")
    runs = find_runs(data)
    found = []
    for run in (p for s in runs.schemes() for p in runs.paths[s]):
        mcap, cfg = resolve_episode(run)
        found.append(Episode(run.name, cfg, load_run_scenario(run, cfg), episode_plan(mcap, cfg), run))
    for name, scheme in ({} if learned_only else REFERENCES).items():
        files = EvalFiles(data / name)
        if not files.episode_log.is_file():
            continue
        if scheme is None:   # `uavsec optimise` keeps its config.toml beside its log
            cfg = resolve_episode(files.root)[1]
        elif (run := reference_run(scheme, data)) is not None:   # a tour flies in that run's configuration
            cfg = load_run_config(run)
        else:
            raise InputFileError(f"{files.root}: a {name} reference, but no {scheme} run in {data} to fly it in")
        found.append(Episode(name, cfg, load_run_scenario(files.root, cfg), episode_plan(files.episode_log, cfg), None))
    if not found:
        raise InputFileError(f"{data}: no evaluated run or reference here (evaluate with `uavsec eval --bench all`)")
    return found


def _range(values: Sequence[float], fmt: str = ".1f") -> str:
    """'LOW to HIGH' of ``values`` ('-' when empty)."""
    values = list(values)
    return f"{min(values):{fmt}} to {max(values):{fmt}}" if values else "-"


def _slots(slots: np.ndarray) -> str:
    """Sorted slot numbers as runs, e.g. '80-86, 90'."""
    return format_runs(consecutive_runs(slots))


# ------------------------------------------------------------------ Q1: zero-rate scheduling (eqn:4.19)

def zero_rate(ep: Episode) -> list[dict]:
    """One row per D of ``ep`` that scheduled a user at secrecy rate 0 while flying (eqn:4.19's argmax of
    I_{m,u} R^sec_{m,u} when no product is > 0) and per other D: those slots, the user, the D's power, the
    products of its users with a positive rate; the other D's scheduled users' secrecy throughput in those
    slots as flown and with this D silent (Mbit), the slots where this D's signal lowers their rate, and the
    most it raises it (Mbit/s, as interference at E)."""
    env, flown = ep.fly()
    dt, rows = env.s.slot_s, []
    sched = np.array([r.scheduled for r in flown])                                   # (N, M)
    rate = np.array([r.scheduled_rate for r in flown])
    for m in range(env.num_d):
        zero = np.flatnonzero((sched[:, m] >= 0) & (rate[:, m] == 0.0))              # rows n - 1
        if zero.size == 0:
            continue
        silent = ep.plan.commands.copy()
        silent[zero, m, 2] = 0.0
        _, quiet = ep.fly(Plan(ep.plan.agents, silent, f"{ep.plan.source} with D{m + 1} silent"))
        mine = env.cluster_of == m
        products = np.concatenate([(r.user_factor * r.user_secrecy)[mine & (r.user_secrecy > 0)]
                                   for r in (flown[n] for n in zero)])
        power = np.array([flown[n].power[m] for n in zero])
        row = {"episode": ep.name, "D": f"D{m + 1}", "zero_rate_slots": zero.size, "slots": _slots(zero + 1),
               "users": ",".join(sorted({f"U{sched[n, m] + 1}" for n in zero})),
               "power_w": _range(power, ".2f"), "mean_power_w": power.mean(), "from_0.7_w": int((power >= 0.7).sum()),
               "products": _range(products, ".3f")}
        for o in (o for o in range(env.num_d) if o != m):          # the other D's scheduled users, same slots
            served = [n for n in zero if sched[n, o] >= 0]
            flown_rate = np.array([flown[n].user_secrecy[sched[n, o]] for n in served])
            quiet_rate = np.array([quiet[n].user_secrecy[sched[n, o]] for n in served])
            rows.append(row | {"other": f"D{o + 1}", "other_mbit": flown_rate.sum() * dt,
                               "silent_mbit": quiet_rate.sum() * dt,
                               "lowered_in": _slots(np.array(served)[flown_rate < quiet_rate] + 1),
                               "max_raise_mbps": (flown_rate - quiet_rate).max(initial=0.0)})
    return rows


def zero_rate_table(data: Sequence[str | Path]) -> pd.DataFrame:
    """:func:`zero_rate` of every evaluation of every folder of ``data``."""
    return pd.DataFrame([row for d in data for ep in episodes(d) for row in zero_rate(ep)])


# ------------------------------------------------------------------ Q2: the energy overdraw (C1)

def fly_keeping_c1(ep: Episode) -> tuple[SecureUavEnv, list[SlotRecord], list[SlotRecord]]:
    """The logged flight as flown and with C1 kept: each UAV set inactive before the slot in which the
    environment's rule (finish once E_i[n] <= 0, Algorithm 1) would leave it below 0 (eqn:4.15)."""
    env, flown = ep.fly()
    stop = np.full(env.num_agents, np.iinfo(int).max)
    for r in flown:
        stop[r.finished & (r.energy < 0.0)] = r.slot
    obs, policy, kept = env.reset(), plan_policy(ep.plan), []
    for n in range(1, ep.plan.num_slots + 1):
        env.active = env.active & (n < stop)            # a new array: SecureUavEnv's state is replaced, not written
        if env.episode_over:
            break
        obs, rec = env.step(*policy(obs))
        kept.append(rec)
    return env, flown, kept


def energy_rows(ep: Episode) -> list[dict]:
    """One row per UAV: E[N] as flown, the energy before its last slot and that slot's propulsion energy,
    E[N] and distance from home (m) as flown and with C1 kept, and the episode's FST both ways."""
    env, flown, kept = fly_keeping_c1(ep)
    fst, fst_c1 = (episode_metrics(env, recs)["fst_mbit"] for recs in (flown, kept))
    rows = []
    for i, agent in enumerate(env.agents):
        last = max(r.slot for r in flown if r.acting[i])
        before = flown[last - 2].energy[i] if last > 1 else env.s.e_max
        end = flown[-1].energy[i]
        rows.append({"episode": ep.name, "scheme": ep.cfg.scheme, "seed": ep.cfg.seed if ep.run else None,
                     "uav": agent, "e_end_j": end, "e_before_last_j": before, "last_slot_j": before - end,
                     "e_end_c1_j": kept[-1].energy[i],
                     "home_m": float(np.linalg.norm(flown[-1].pos[i] - env.end[i])),
                     "home_c1_m": float(np.linalg.norm(kept[-1].pos[i] - env.end[i])),
                     "arrival_radius_m": env.s.arrival_radius, "fst_mbit": fst, "fst_c1_mbit": fst_c1})
    return rows


def energy_table(data: Sequence[str | Path]) -> pd.DataFrame:
    """:func:`energy_rows` of every evaluation of every folder of ``data`` (column ``data``: the folder)."""
    return pd.DataFrame([row | {"data": display(Path(d))}
                         for d in data for ep in episodes(d) for row in energy_rows(ep)])


def energy_report(table: pd.DataFrame) -> str:
    """The per-episode table and the summary lines of docs/reproduction.md's question 2."""
    per = table.groupby(["data", "episode"], sort=False).agg(
        scheme=("scheme", "first"), seed=("seed", "first"), e_end_mean=("e_end_j", "mean"),
        e_end_min=("e_end_j", "min"), e_end_max=("e_end_j", "max"), e_end_c1_min=("e_end_c1_j", "min"),
        fst=("fst_mbit", "first"), fst_c1=("fst_c1_mbit", "first")).reset_index()
    per["fst_change"] = per.fst_c1 - per.fst
    per["seed"] = per.seed.astype("Int64")   # references have none
    lines = [per.round(1).to_string(index=False), ""]
    for data, t in table.groupby("data", sort=False):
        learned = t[t.seed.notna()]
        if len(learned):
            means = ", ".join(f"{s} {learned[learned.scheme == s].e_end_j.mean():.1f}" for s in SCHEMES
                              if (learned.scheme == s).any())
            share = (-learned.e_end_j / learned.last_slot_j).mean()
            lines.append(f"{data}: learned, {len(learned)} UAVs of {learned.episode.nunique()} evaluations: "
                         f"E[N] mean {learned.e_end_j.mean():.1f} J ({_range(learned.e_end_j)}; per scheme "
                         f"{means}), -E[N] / last slot's energy mean {share:.2f}, last slot "
                         f"{_range(learned.last_slot_j, '.0f')} J, before it {_range(learned.e_before_last_j)} J")
        lines.append(f"{data}: with C1 kept every UAV ends with E[N] >= 0: {bool((t.e_end_c1_j >= 0).all())}")
        change = per[per.data == data].fst_change
        lines.append(f"{data}: FST change with C1 {_range(change)} Mbit; seeds whose scheme ranking "
                     f"changes: {_ranking_changes(per[per.data == data]) or 'none'}")
        radius = t.arrival_radius_m
        flips = t[(t.home_m <= radius) != (t.home_c1_m <= radius)]
        lines += [f"{data}: arrival changes: {r.episode} {r.uav} {r.home_m:.1f} -> {r.home_c1_m:.1f} m from home"
                  for r in flips.itertuples()] or [f"{data}: arrival changes: none"]
    return "\n".join(lines)


def _ranking_changes(per: pd.DataFrame) -> list[int]:
    """The seeds whose order of the schemes by FST differs with C1 kept."""
    learned = per[per.seed.notna()]
    order = {col: learned.sort_values(col).groupby("seed").scheme.agg(tuple) for col in ("fst", "fst_c1")}
    return [int(s) for s in order["fst"].index if order["fst"][s] != order["fst_c1"][s]]


# ------------------------------------------------------------------ Q3: Ben1's sign against k_gp and R_max

def evaluate_in_memory(ep: Episode, cfg: Config) -> dict[str, float]:
    """The episode metrics of ``ep``'s trained actors flown deterministically in ``cfg`` (nothing written)."""
    if ep.run is None or not RunFiles(ep.run).policy.is_file():
        raise InputFileError(f"{ep.run or ep.name}: no policy.pt to evaluate again "
                             "(ben1-sign flies the trained actors)")
    env = SecureUavEnv(cfg, ep.scenario)
    return episode_metrics(env, run_episode(env, learned_policy(ep.run, env)))


def ben1_sign(eps: Sequence[Episode], grid: dict[str, Sequence[float]] = GRID) -> pd.DataFrame:
    """One row per learned episode of ``eps``, field, value and flight: ``flight`` "evaluated" is a Ben1 policy
    flown again in the changed configuration, "logged" a logged evaluation (any scheme) scored again in it;
    FST (eqn:4.21), total secrecy throughput, and how many of its UAVs came home."""
    rows = []
    for ep in (ep for ep in eps if ep.run is not None):
        for field, values in grid.items():
            for value in values:
                cfg = with_overrides(ep.cfg, {"scenario": {field: value}})
                env, recs = ep.fly(cfg=cfg)
                flights = {"logged": episode_metrics(env, recs)}
                if ep.cfg.scheme == "ben1":
                    flights["evaluated"] = evaluate_in_memory(ep, cfg)
                rows += [{"field": field, "value": value, "flight": flight, "scheme": ep.cfg.scheme,
                          "seed": ep.cfg.seed, "fst_mbit": met["fst_mbit"],
                          "total_secrecy_mbit": met["total_secrecy_mbit"],
                          "home": sum(int(met[f"arrived_{a}"]) for a in env.agents), "uavs": env.num_agents}
                         for flight, met in flights.items()]
    return pd.DataFrame(rows)


def ben1_report(table: pd.DataFrame) -> str:
    """:func:`ben1_sign` as docs/reproduction.md's table: Ben1 evaluated per seed (with its total secrecy
    throughput and UAVs home), then the FST range of each scheme's logged flights scored again."""
    lines = []
    for (field, value), t in table.groupby(["field", "value"], sort=False):
        evaluated = t[t.flight == "evaluated"].set_index("seed").sort_index()
        logged = {s: g.set_index("seed").sort_index().fst_mbit for s, g in t[t.flight == "logged"].groupby("scheme")}
        same = "ben1" in logged and logged["ben1"].round(9).equals(evaluated.fst_mbit.round(9))
        lines.append({"field": field, "value": f"{value:g}",
                      "ben1_evaluated_s" + "/".join(map(str, evaluated.index)):
                          " / ".join(f"{v:.1f}" for v in evaluated.fst_mbit),
                      **{f"{s}_logged": "the same" if s == "ben1" and same else _range(logged[s])
                         for s in SCHEMES if s in logged},
                      "ben1_evaluated_secrecy": _range(evaluated.total_secrecy_mbit),
                      "ben1_evaluated_home": f"{evaluated.home.sum()} of {evaluated.uavs.sum()}"})
    return pd.DataFrame(lines).to_string(index=False)


# ------------------------------------------------------------------ command line

def main(argv: Sequence[str] | None = None) -> int:
    """Print the table of one question; a bad folder is one ``error:`` line on stderr and exit code 2."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("question", choices=("zero-rate", "energy", "ben1-sign"))
    ap.add_argument("--data", action="append", metavar="DIR",
                    help="a sweep or runs folder with evaluations (repeatable; default figures/paper5/data, "
                         "and figures/data for energy)")
    args = ap.parse_args(argv)
    data = args.data or ([RUN4, DEFAULT_SCENARIO] if args.question == "energy" else [RUN4])
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 30)

    def work() -> None:
        if args.question == "zero-rate":
            print(zero_rate_table(data).round(3).to_string(index=False))
        elif args.question == "energy":
            print(energy_report(energy_table(data)))
        else:
            for d in data:
                print(f"== {display(Path(d))}\n{ben1_report(ben1_sign(episodes(d, learned_only=True)))}")
    return one_line_errors(work)


if __name__ == "__main__":
    raise SystemExit(main())
