"""Scripted plans: read and validate a plan CSV, and fly it as a policy.

A plan CSV has the columns ``slot,uav,speed,heading,power``: one row per slot
(1, 2, ..., N without gaps) and per controlled UAV (D1..DM and J; no J in Ben2),
with the commanded speed in m/s (0..v_max), the heading in rad (-pi..pi) and
the transmit power in W (0..P_max of that UAV). Values out of range are an
error, never clipped: a plan is meant to be flown exactly as written.

Every problem raises :class:`~uavsec.errors.InputFileError` with one line that
names the file, the data row (1-based, not counting the header) with its CSV
line number, the column, and what is accepted.
"""
from __future__ import annotations

import csv
import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config
from .errors import InputFileError

COLUMNS = ("slot", "uav", "speed", "heading", "power")
# Rounding slack for headings printed with few digits (3.1416 > pi); the value is used as
# written (cos/sin are periodic), not clipped.
HEADING_SLACK_RAD = 1e-4


@dataclass
class Plan:
    """A validated plan: ``commands[n, i] = (speed, heading, power)`` of agent i in slot n + 1."""

    agents: list[str]        # env agent order: D1..DM (+ J)
    commands: np.ndarray     # (N, A, 3)
    source: str = "plan"

    @property
    def num_slots(self) -> int:
        return int(self.commands.shape[0])

    @property
    def speed(self) -> np.ndarray:
        return self.commands[..., 0]

    @property
    def heading(self) -> np.ndarray:
        return self.commands[..., 1]

    @property
    def power(self) -> np.ndarray:
        return self.commands[..., 2]


def plan_agents(cfg: Config) -> tuple[list[str], np.ndarray]:
    """The controlled UAVs of ``cfg`` in env order and the maximum power of each (C8, C9)."""
    s = cfg.scenario
    agents = [f"D{m + 1}" for m in range(s.num_uavs)] + (["J"] if cfg.has_jammer else [])
    p_max = np.array([s.uav_max_power] * s.num_uavs + ([s.jammer_max_power] if cfg.has_jammer else []))
    return agents, p_max


def _read_rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and (line number, fields) of each non-blank data line."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader]
    except FileNotFoundError:
        raise InputFileError(f"{path}: plan file not found") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, expected a plan CSV file") from None
    except (PermissionError, UnicodeDecodeError, csv.Error) as exc:
        raise InputFileError(f"{path}: cannot read plan CSV ({exc.__class__.__name__}: {exc})") from None
    rows = [(ln, r) for ln, r in rows if any(f.strip() for f in r)]
    if not rows:
        raise InputFileError(f"{path}: empty file; expected a header {','.join(COLUMNS)} and one row per slot and UAV")
    header = [h.strip().lower() for h in rows[0][1]]
    return header, rows[1:]


def _check_header(path: Path, header: list[str]) -> dict[str, int]:
    expected = ",".join(COLUMNS)
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        hints = [difflib.get_close_matches(h, COLUMNS, n=1, cutoff=0.5) for h in unknown]
        text = ", ".join(f"{h!r}" + (f" (did you mean {m[0]}?)" if m else "") for h, m in zip(unknown, hints))
        raise InputFileError(f"{path}: unknown column(s) {text}; expected the header {expected}")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputFileError(f"{path}: missing column(s) {', '.join(missing)}; expected the header {expected}")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise InputFileError(f"{path}: column(s) {', '.join(dup)} given twice; expected the header {expected}")
    return {c: header.index(c) for c in COLUMNS}


def read_plan(path: str | Path, cfg: Config) -> Plan:
    """Read and validate a plan CSV for the UAVs and limits of ``cfg``; see the module docstring."""
    path = Path(path)
    header, rows = _read_rows(path)
    col = _check_header(path, header)
    if not rows:
        raise InputFileError(f"{path}: no data rows; expected one row per slot (from 1) and UAV")
    agents, p_max = plan_agents(cfg)
    index_of = {a: i for i, a in enumerate(agents)}
    v_max = cfg.scenario.v_max
    accepted_uavs = ", ".join(agents) + (" (scheme ben2 has no jammer J)" if not cfg.has_jammer else "")
    # limits per numeric column: (low, high, text of what is accepted)
    entries: dict[tuple[int, int], int] = {}  # (slot, agent) -> line
    values: list[tuple[int, int, float, float, float]] = []
    for r, (line, fields) in enumerate(rows, start=1):
        where = f"{path}: row {r} (line {line})"
        if len(fields) != len(header):
            raise InputFileError(f"{where}: {len(fields)} fields, expected {len(header)} ({','.join(header)})")
        raw = {c: fields[i].strip() for c, i in col.items()}
        try:
            slot_f = float(raw["slot"])
        except ValueError:
            slot_f = math.nan
        if not (math.isfinite(slot_f) and slot_f.is_integer() and slot_f >= 1):
            raise InputFileError(f"{where}, column slot: {raw['slot']!r} is not accepted; expected an integer >= 1")
        slot = int(slot_f)
        uav = raw["uav"].upper()
        if uav not in index_of:
            raise InputFileError(f"{where}, column uav: {raw['uav']!r} is not a UAV of this configuration; "
                                 f"accepted: {accepted_uavs}")
        i = index_of[uav]
        nums = []
        limits = {"speed": (0.0, v_max, f"0 <= speed <= v_max = {v_max:g} m/s"),
                  "heading": (-math.pi - HEADING_SLACK_RAD, math.pi + HEADING_SLACK_RAD, "-pi <= heading <= pi rad"),
                  "power": (0.0, float(p_max[i]), f"0 <= power <= P_max = {p_max[i]:g} W for {uav}")}
        for c in ("speed", "heading", "power"):
            lo, hi, text = limits[c]
            try:
                v = float(raw[c])
            except ValueError:
                raise InputFileError(f"{where}, column {c}: {raw[c]!r} is not a number; accepted: {text}") from None
            if not math.isfinite(v):
                raise InputFileError(f"{where}, column {c}: {raw[c]!r} is not a finite number; accepted: {text}")
            if not lo <= v <= hi:
                raise InputFileError(f"{where}, column {c}: {v:g} is out of range; accepted: {text} (no clipping)")
            nums.append(v)
        if (slot, i) in entries:
            raise InputFileError(f"{where}: duplicate row for slot {slot}, uav {uav} "
                                 f"(first given at line {entries[slot, i]}); give one row per slot and UAV")
        entries[slot, i] = line
        values.append((slot, i, *nums))
    arr = np.array(values, dtype=float)
    slots = arr[:, 0].astype(int)
    n = int(slots.max())
    present = np.zeros((n, len(agents)), dtype=bool)
    present[slots - 1, arr[:, 1].astype(int)] = True
    empty = np.flatnonzero(~present.any(axis=1))
    if empty.size:
        raise InputFileError(f"{path}: slot {empty[0] + 1} is missing; slots must run 1..{n} without gaps, "
                             f"each with one row per UAV ({', '.join(agents)})")
    gap_slot, gap_agent = np.argwhere(~present)[0] if (~present).any() else (None, None)
    if gap_slot is not None:
        raise InputFileError(f"{path}: slot {gap_slot + 1} has no row for uav {agents[gap_agent]}; "
                             f"every slot needs one row per UAV ({', '.join(agents)})")
    commands = np.zeros((n, len(agents), 3))
    commands[slots - 1, arr[:, 1].astype(int)] = arr[:, 2:]
    return Plan(agents=agents, commands=commands, source=str(path))


class PlanPolicy:
    """A policy (obs -> speed, heading, power) that replays a plan: slot n uses plan row n.

    It counts its calls, which matches :func:`uavsec.metrics.run_episode` (one call per
    slot after ``reset``); call :meth:`reset` before flying the plan a second time.
    Fly it with ``run_episode(env, policy, max_slots=plan.num_slots)``.
    """

    def __init__(self, plan: Plan):
        self.plan = plan
        self.slot = 0

    def reset(self) -> None:
        self.slot = 0

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.slot >= self.plan.num_slots:
            raise RuntimeError(f"plan {self.plan.source} has only {self.plan.num_slots} slots; "
                               "pass max_slots=plan.num_slots to run_episode")
        if obs.shape[0] != len(self.plan.agents):
            raise RuntimeError(f"plan is for agents {self.plan.agents}, the environment has {obs.shape[0]}")
        cmd = self.plan.commands[self.slot]
        self.slot += 1
        return cmd[:, 0].copy(), cmd[:, 1].copy(), cmd[:, 2].copy()


def plan_policy(plan: Plan) -> PlanPolicy:
    """A fresh :class:`PlanPolicy` replaying ``plan`` from slot 1."""
    return PlanPolicy(plan)
