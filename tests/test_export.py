"""`uavsec export`: the column contract, and an independent check of the exported numbers.

The second half checks that the exported tables hold exactly what the environment computed
for the same plan; the physics itself is checked in tests/test_env.py (an independent scalar
reference and golden episodes), once.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uavsec.config import load_config
from uavsec.env import SecureUavEnv
from uavsec.stages.evaluate import evaluate_plan
from uavsec.runfiles.export import episode_tables, export_tables
from uavsec.stages.metrics import run_episode
from uavsec.stages.plan_csv import plan_policy, read_plan
from uavsec.model.scenario import build_scenario

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "tour_plan.csv"

UAV_COLUMNS = ["slot", "uav", "x", "y", "speed", "heading", "power_w", "energy_j", "accel_violation",
               "distance_violation", "scheduled_user", "secrecy_rate_mbps", "fairness_index", "fairness_met"]
USER_COLUMNS = ["slot", "user", "cluster", "x", "y", "secrecy_rate_mbps", "fairness_factor", "cum_secrecy_mbit",
                "scheduled"]

E_MAX = 13000.0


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


def test_tables_hold_what_the_environment_computed(run):
    # the plan flown again through the environment (whose physics tests/test_env.py checks against an
    # independent scalar reference and golden episodes): every exported number is the slot record's
    out, summary, t = run
    cfg = load_config()
    env = SecureUavEnv(cfg, build_scenario(cfg))
    records = run_episode(env, plan_policy(read_plan(EXAMPLE, cfg)))
    assert len(records) == summary["slots"]
    uav = t["uav_slots"].set_index(["slot", "uav"])
    user = t["user_slots"].set_index(["slot", "user"])
    users = [f"U{k + 1}" for k in range(env.num_users)]
    for r in records:
        n = r.slot
        for i, a in enumerate(env.agents):
            row = uav.loc[(n, a)]
            np.testing.assert_allclose(row[["x", "y"]].to_numpy(float), r.pos[i], rtol=1e-12)
            np.testing.assert_allclose(row[["speed", "heading", "power_w", "energy_j"]].to_numpy(float),
                                       [r.speed[i], r.heading[i], r.power[i], r.energy[i]], rtol=1e-12)
            assert (row["accel_violation"], row["distance_violation"]) == (r.accel_violation[i],
                                                                            r.distance_violation[i])
            if i < env.num_d:
                k = r.scheduled[i]
                assert row["scheduled_user"] == (users[k] if k >= 0 else "")
                assert row["fairness_index"] == pytest.approx(r.jain[i], rel=1e-12)
                assert bool(row["fairness_met"]) == r.latch[i]
                if k >= 0:
                    assert row["secrecy_rate_mbps"] == pytest.approx(r.scheduled_rate[i], rel=1e-12)
        np.testing.assert_allclose(uav.loc[(n, "E"), ["x", "y"]].to_numpy(float), r.eve_pos, rtol=1e-12)
        rows = user.loc[n].loc[users]
        np.testing.assert_allclose(rows["secrecy_rate_mbps"].to_numpy(float), r.user_secrecy, rtol=1e-12)
        np.testing.assert_allclose(rows["fairness_factor"].to_numpy(float), r.user_factor, rtol=1e-12)
        np.testing.assert_allclose(rows["cum_secrecy_mbit"].to_numpy(float), r.user_rcum, rtol=1e-12)
        assert rows["scheduled"].tolist() == r.user_scheduled.tolist()
    assert summary["fst_mbit"] == pytest.approx(sum(r.fst for r in records), rel=1e-9)
    assert json.loads((out / "summary.json").read_text())["fst_mbit"] == pytest.approx(summary["fst_mbit"])


def test_bad_format_and_bad_file(tmp_path):
    from uavsec.errors import InputFileError, UavsecError
    with pytest.raises(UavsecError, match="accepted formats are csv, parquet"):
        export_tables(tmp_path / "x.mcap", "xlsx", tmp_path / "o")
    (tmp_path / "x.mcap").write_text("hello")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        export_tables(tmp_path / "x.mcap", "csv", tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_existing_tables_are_replaced_only_with_force(run, tmp_path):
    from uavsec.errors import UavsecError
    out, _, _ = run
    (tmp_path / "user_slots.csv").write_text("mine")
    with pytest.raises(UavsecError, match="user_slots.csv: already exists"):
        export_tables(out / "episode.mcap", "csv", tmp_path)
    assert (tmp_path / "user_slots.csv").read_text() == "mine" and not (tmp_path / "uav_slots.csv").exists()
    export_tables(out / "episode.mcap", "parquet", tmp_path)  # another format is another pair of tables
    export_tables(out / "episode.mcap", "csv", tmp_path, force=True)
    assert list(pd.read_csv(tmp_path / "user_slots.csv").columns) == USER_COLUMNS


def test_summary_splits_fst_by_d_and_names_the_latch_slot_as_the_logged_tables_do(run):
    """summary.json's per-D FST is the cluster's sum of factor x rate over its scheduled users in user_slots,
    and its latch slot the first slot the D's fairness_met is true in uav_slots (eqn:4.17, eqn:4.21)."""
    _, summary, tables = run
    user, uav = tables["user_slots"], tables["uav_slots"]
    served = user[user["scheduled"]]
    by_cluster = (served["fairness_factor"] * served["secrecy_rate_mbps"]).groupby(served["cluster"]).sum()
    assert summary["fst_by_d_mbit"] == pytest.approx(by_cluster.to_dict(), rel=1e-9)
    assert sum(summary["fst_by_d_mbit"].values()) == pytest.approx(summary["fst_mbit"], rel=1e-9)
    for d, slot in summary["latched_from_slot"].items():
        met = uav[(uav["uav"] == d) & (uav["fairness_met"] == True)]["slot"]  # noqa: E712 (nullable boolean)
        assert slot == (int(met.min()) if len(met) else None)
