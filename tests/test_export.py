"""`uavsec export`: the column contract, and an independent check of the exported numbers.

The second half re-derives positions, energy, secrecy rates, the schedule and the
fairness bookkeeping from the exported tables and the plan with plain loops written
from the paper / model.md, not with uavsec's functions.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uavsec.config import load_config
from uavsec.evaluate import evaluate_plan
from uavsec.export import episode_tables, export_tables

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "tour_plan.csv"

UAV_COLUMNS = ["slot", "uav", "x", "y", "speed", "heading", "power_w", "energy_j", "accel_violation",
               "distance_violation", "scheduled_user", "secrecy_rate_mbps", "fairness_index", "fairness_met"]
USER_COLUMNS = ["slot", "user", "cluster", "x", "y", "secrecy_rate_mbps", "fairness_factor", "cum_secrecy_mbit",
                "scheduled"]

# model.md / Table II constants, typed in again on purpose
H, FC, C = 70.0, 2e9, 3e8
ETA_A, ETA_B, ETA_LOS, ETA_NLOS = 12.08, 0.11, 1.6, 23.0
BETA0 = 1e-5                     # -50 dB
NOISE_W = 1e-3 * 10 ** (-17.0) * 1e6   # -170 dBm/Hz over 1 MHz = 1e-14 W
B_MHZ = 1.0
R_MAX, K_GP, K_F = 150.0, 0.05, 0.95
E_MAX = 13000.0
USERS = [(60, 120), (100, 420), (150, 230), (40, 320), (190, 70), (300, 110), (360, 420), (430, 260), (460, 70),
         (290, 200)]
CLUSTER = [0] * 5 + [1] * 5      # default layout: U1-U5 -> D1, U6-U10 -> D2 (issue 2)


def propulsion_w(v: float) -> float:
    """Zeng, Xu, Zhang 2019, eqn (12) with Table I values."""
    p0, pi, utip, v0, d0, rho, s, a = 79.86, 88.63, 120.0, 4.03, 0.6, 1.225, 0.05, 0.503
    induced = pi * math.sqrt(math.sqrt(1 + v ** 4 / (4 * v0 ** 4)) - v * v / (2 * v0 ** 2))
    return p0 * (1 + 3 * v * v / utip ** 2) + induced + 0.5 * d0 * rho * s * a * v ** 3


def a2g_gain(dx: float, dy: float) -> float:
    d = math.sqrt(dx * dx + dy * dy + H * H)
    theta = math.degrees(math.asin(H / d))
    p_los = 1 / (1 + ETA_A * math.exp(-ETA_B * (theta - ETA_A)))
    loss = 20 * math.log10(d) + 20 * math.log10(FC) + 20 * math.log10(4 * math.pi / C) \
        + p_los * ETA_LOS + (1 - p_los) * ETA_NLOS
    return 10 ** (-loss / 10)


def a2a_gain(dx: float, dy: float) -> float:
    return BETA0 / max(dx * dx + dy * dy, 1.0)


def secrecy_rates(d_pos, d_pow, j_pos, j_pow, e_pos) -> list[float]:
    """[R_{m,u} - R_{m,E}]^+ for every user from its own cluster's D (eqn:4.9 - eqn:4.11), loops only."""
    out = []
    for k, (ux, uy) in enumerate(USERS):
        m = CLUSTER[k]
        rx = [d_pow[i] * a2g_gain(d_pos[i][0] - ux, d_pos[i][1] - uy) for i in range(2)]
        jam = j_pow * a2g_gain(j_pos[0] - ux, j_pos[1] - uy)
        r_user = B_MHZ * math.log2(1 + rx[m] / (NOISE_W + sum(rx) - rx[m] + jam))
        ex = [d_pow[i] * a2a_gain(d_pos[i][0] - e_pos[0], d_pos[i][1] - e_pos[1]) for i in range(2)]
        ejam = j_pow * a2a_gain(j_pos[0] - e_pos[0], j_pos[1] - e_pos[1])
        r_eve = B_MHZ * math.log2(1 + ex[m] / (NOISE_W + sum(ex) - ex[m] + ejam))
        out.append(max(r_user - r_eve, 0.0))
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    summary = evaluate_plan(load_config(), EXAMPLE, out)
    return out, summary, episode_tables(out / "episode.mcap")


def test_columns_exactly_as_contract_in_csv_and_parquet(run, tmp_path):
    out, summary, tables = run
    assert list(tables["uav_slots"].columns) == UAV_COLUMNS
    assert list(tables["user_slots"].columns) == USER_COLUMNS
    for fmt in ("csv", "parquet"):
        paths = export_tables(out / "episode.mcap", fmt, tmp_path / fmt)
        assert [p.name for p in paths] == [f"uav_slots.{fmt}", f"user_slots.{fmt}"]
        read = pd.read_csv if fmt == "csv" else pd.read_parquet
        uav, user = read(paths[0]), read(paths[1])
        assert list(uav.columns) == UAV_COLUMNS and list(user.columns) == USER_COLUMNS
        n = summary["slots"]
        assert len(uav) == 4 * (n + 1) and len(user) == 10 * n
        assert sorted(uav["slot"].unique()) == list(range(n + 1))
        assert sorted(user["slot"].unique()) == list(range(1, n + 1))
        assert list(uav["uav"][:4]) == ["D1", "D2", "J", "E"]
        np.testing.assert_allclose(uav["energy_j"].to_numpy(float), tables["uav_slots"]["energy_j"], equal_nan=True)
    assert not list(tmp_path.glob("**/*.tmp"))


def test_start_state_and_empty_fields(run):
    _, _, t = run
    uav = t["uav_slots"]
    s0 = uav[uav.slot == 0].set_index("uav")
    np.testing.assert_allclose(s0.loc[["D1", "D2", "J", "E"], ["x", "y"]].to_numpy(),
                               [[200, 0], [300, 0], [250, 250], [0, 300]])
    assert (s0["speed"] == 0).all() and (s0.loc[["D1", "D2", "J"], "energy_j"] == E_MAX).all()
    assert (s0.loc[["D1", "D2", "J"], "power_w"] == 0).all()
    assert s0.loc["E", ["power_w", "energy_j"]].isna().all()
    not_d = uav[uav.uav.isin(["J", "E"])]
    assert (not_d["scheduled_user"] == "").all() and not_d["secrecy_rate_mbps"].isna().all()
    assert not_d["fairness_index"].isna().all() and not_d["fairness_met"].isna().all()
    d = uav[uav.uav.str.startswith("D") & (uav.slot >= 1) & (uav.power_w > 0)]
    assert d["scheduled_user"].str.fullmatch(r"U\d+").all() and d["fairness_met"].notna().all()
    user = t["user_slots"]
    assert set(user["cluster"]) == {"D1", "D2"} and user.loc[user.user == "U7", "cluster"].iloc[0] == "D2"


def test_tables_agree_with_the_equations(run):
    out, summary, t = run
    uav, user = t["uav_slots"], t["user_slots"]
    plan = pd.read_csv(EXAMPLE)
    n_slots = summary["slots"]
    node = {a: uav[uav.uav == a].set_index("slot") for a in ("D1", "D2", "J", "E")}
    u_rate = user.pivot(index="slot", columns="user", values="secrecy_rate_mbps")[[f"U{k + 1}" for k in range(10)]]
    u_sched = user.pivot(index="slot", columns="user", values="scheduled")[[f"U{k + 1}" for k in range(10)]]
    u_cum = user.pivot(index="slot", columns="user", values="cum_secrecy_mbit")[[f"U{k + 1}" for k in range(10)]]
    u_fac = user.pivot(index="slot", columns="user", values="fairness_factor")[[f"U{k + 1}" for k in range(10)]]

    # E's straight line at 5 m/s (model.md sec. 2)
    for n in (0, 1, 37, n_slots):
        assert (node["E"].loc[n, "x"], node["E"].loc[n, "y"]) == pytest.approx((min(5.0 * n, 510.0), 300.0))

    # kinematics (eqn:1, eqn:2, C7) and energy (eqn:4.15) of every slot, from the plan's commands
    for a in ("D1", "D2", "J"):
        cmd = plan[plan.uav == a].set_index("slot")
        tab = node[a]
        for n in range(1, n_slots + 1):
            prev = tab.loc[n - 1]
            if prev["energy_j"] <= 0:     # finished: stays put, energy frozen
                assert tab.loc[n, "energy_j"] == prev["energy_j"] and tab.loc[n, "x"] == prev["x"]
                continue
            v_prev = prev["speed"]
            acc = min(max(cmd.loc[n, "speed"] - v_prev, -5.0), 5.0)
            step = v_prev + acc / 2
            phi = cmd.loc[n, "heading"]
            assert tab.loc[n, "x"] == pytest.approx(prev["x"] + step * math.cos(phi), abs=1e-9)
            assert tab.loc[n, "y"] == pytest.approx(prev["y"] + step * math.sin(phi), abs=1e-9)
            assert tab.loc[n, "speed"] == pytest.approx(min(max(v_prev + acc, 0.0), 20.0), abs=1e-12)
            assert tab.loc[n, "energy_j"] == pytest.approx(prev["energy_j"] - propulsion_w(tab.loc[n, "speed"]),
                                                           abs=1e-6)
            assert tab.loc[n, "power_w"] == pytest.approx(cmd.loc[n, "power"])

    # secrecy rates (eqn:4.9 - eqn:4.11) of a few slots, from the exported positions and powers
    for n in (1, 9, 23, 48, 71, n_slots - 3):
        d_pos = [(node[a].loc[n, "x"], node[a].loc[n, "y"]) for a in ("D1", "D2")]
        d_pow = [node[a].loc[n, "power_w"] for a in ("D1", "D2")]
        mine = secrecy_rates(d_pos, d_pow, (node["J"].loc[n, "x"], node["J"].loc[n, "y"]), node["J"].loc[n, "power_w"],
                             (node["E"].loc[n, "x"], node["E"].loc[n, "y"]))
        np.testing.assert_allclose(u_rate.loc[n].to_numpy(float), mine, rtol=1e-9, atol=1e-12)
        assert max(mine) > 0.5

    # fairness bookkeeping and fair scheduling (eqn:4.17 - eqn:4.21), slot by slot, from the rates
    rcum, latch, jain_prev, fst = [0.0] * 10, [False, False], [0.0, 0.0], 0.0
    for n in range(1, n_slots + 1):
        rates = u_rate.loc[n].to_numpy(float)
        latch = [latch[m] or jain_prev[m] >= K_F for m in range(2)]
        factor = [1.0 if latch[CLUSTER[k]] else 2 / (1 + math.exp((rcum[k] - R_MAX) * K_GP)) - 1 for k in range(10)]
        np.testing.assert_allclose(u_fac.loc[n].to_numpy(float), factor, rtol=1e-12)
        for m, a in enumerate(("D1", "D2")):
            row = node[a].loc[n]
            assert bool(row["fairness_met"]) == latch[m]
            if node[a].loc[n - 1, "energy_j"] <= 0:    # finished: schedules nobody
                assert row["scheduled_user"] == "" and not any(u_sched.loc[n].iloc[k] for k in range(10)
                                                                if CLUSTER[k] == m)
                continue
            members = [k for k in range(10) if CLUSTER[k] == m]
            best = members[0]
            for k in members:          # argmax of factor * rate, ties to the lowest index
                if factor[k] * rates[k] > factor[best] * rates[best]:
                    best = k
            assert row["scheduled_user"] == f"U{best + 1}"
            assert row["secrecy_rate_mbps"] == pytest.approx(rates[best])
            assert [bool(u_sched.loc[n].iloc[k]) for k in members] == [k == best for k in members]
            fst += factor[best] * rates[best]
            rcum[best] += rates[best]
        np.testing.assert_allclose(u_cum.loc[n].to_numpy(float), rcum, rtol=1e-9, atol=1e-9)
        for m, a in enumerate(("D1", "D2")):
            x = [rcum[k] for k in range(10) if CLUSTER[k] == m]
            jain = sum(x) ** 2 / (len(x) * sum(v * v for v in x)) if any(x) else 0.0
            assert node[a].loc[n, "fairness_index"] == pytest.approx(jain, rel=1e-9)
            jain_prev[m] = jain
    assert summary["fst_mbit"] == pytest.approx(fst, rel=1e-9)
    assert json.loads((out / "summary.json").read_text())["fst_mbit"] == pytest.approx(fst, rel=1e-9)


def test_bad_format_and_bad_file(tmp_path):
    from uavsec.errors import InputFileError, UavsecError
    with pytest.raises(UavsecError, match="accepted formats are csv, parquet"):
        export_tables(tmp_path / "x.mcap", "xlsx", tmp_path / "o")
    (tmp_path / "x.mcap").write_text("hello")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        export_tables(tmp_path / "x.mcap", "csv", tmp_path / "o")
    assert not (tmp_path / "o").exists()
