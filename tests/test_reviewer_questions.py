"""examples/reviewer_questions.py on the committed Run 4 data: the numbers docs/reproduction.md's
"Questions a reviewer would ask" reports come out of it (expected values below are the docs' roundings),
and a bad folder is one error line with exit code 2."""
from __future__ import annotations

import pandas as pd
import pytest

from conftest import REPO, module_from_file

rq = module_from_file(REPO / "examples" / "reviewer_questions.py")


@pytest.fixture(scope="module")
def run4() -> list:
    """Every committed Run 4 evaluation (15 learned, 3 references), read once."""
    return rq.episodes(rq.RUN4)


def test_q1_zero_rate_scheduling(run4):
    """eqn:4.19 takes a zero: SCTPD seed 0's D2 "serves" U7 at 0 Mbit/s in slots 80-98 while it transmits,
    and D1's users would have got 24.1 instead of 15.4 Mbit with D2 silent; seed 2's D2 in 84-100."""
    rows = {(r["episode"], r["D"]): r for ep in run4 for r in rq.zero_rate(ep)}
    s0 = rows["sctpd-s0", "D2"]
    assert (s0["zero_rate_slots"], s0["slots"], s0["users"], s0["power_w"]) == (19, "80-98", "U7", "0.03 to 0.99")
    assert round(s0["mean_power_w"], 2) == 0.58 and s0["from_0.7_w"] == 11 and s0["products"].startswith("-0.014")
    assert (round(s0["other_mbit"], 1), round(s0["silent_mbit"], 1)) == (15.4, 24.1)
    assert s0["lowered_in"] == "80-86" and round(s0["max_raise_mbps"], 2) == 0.28
    s2 = rows["sctpd-s2", "D2"]
    assert (s2["zero_rate_slots"], s2["slots"], s2["power_w"]) == (17, "84-100", "0.29 to 0.99")
    others = {k: r["zero_rate_slots"] for k, r in rows.items() if k not in {("sctpd-s0", "D2"), ("sctpd-s2", "D2")}}
    assert others.pop(("optimised", "D2")) == 11 and set(others.values()) == {1}


def test_q2_energy_overdraw_and_c1(run4):
    """C1 (E[N] >= 0): the 40 learned UAVs end at -74.5 J on average; flown again with C1 kept, every UAV
    ends >= 0, the FST moves by -7.3 to +4.9 Mbit and two UAVs end nearer home."""
    table = pd.DataFrame([row | {"data": "run4"} for ep in run4 for row in rq.energy_rows(ep)])
    learned = table[table.seed.notna()]
    assert len(learned) == 40 and round(learned.e_end_j.mean(), 1) == -74.5
    assert (round(learned.e_end_j.min(), 1), round(learned.e_end_j.max(), 1)) == (-148.4, -6.6)
    assert [round(learned[learned.scheme == s].e_end_j.mean()) for s in ("sctpd", "ben1", "ben2")] == [-73, -78, -71]
    assert round((-learned.e_end_j / learned.last_slot_j).mean(), 2) == 0.48
    assert (round(learned.last_slot_j.min()), round(learned.last_slot_j.max())) == (126, 176)
    assert (table.e_end_c1_j >= 0).all()
    fst = table.groupby("episode").agg(fst=("fst_mbit", "first"), c1=("fst_c1_mbit", "first")).round(1)
    assert fst.loc[["tour", "tour_ben2", "optimised"]].values.tolist() == [[915.4, 913.6], [1095.9, 1091.5],
                                                                           [1546.5, 1539.2]]
    assert (round((fst.c1 - fst.fst).min(), 1), round((fst.c1 - fst.fst).max(), 1)) == (-7.3, 4.9)
    refs = table[table.seed.isna()].groupby("episode").e_end_j.mean().round(1)
    assert refs[["tour", "tour_ben2", "optimised"]].tolist() == [-83.6, -78.5, -64.4]
    flips = table[(table.home_m <= table.arrival_radius_m) != (table.home_c1_m <= table.arrival_radius_m)]
    assert [(r.episode, r.uav, round(r.home_m, 1), round(r.home_c1_m, 1)) for r in flips.itertuples()] == [
        ("sctpd-s1", "J", 22.0, 11.9), ("ben2-s1", "D2", 30.6, 14.1)]
    report = rq.energy_report(table)
    assert "seeds whose scheme ranking changes: none" in report and "E[N] >= 0: True" in report


def test_q2_default_scenario_references():
    """The references of figures/data (the default scenario): E[N] and the tour's FST with C1 kept."""
    references = [ep for ep in rq.episodes(rq.DEFAULT_SCENARIO) if ep.run is None]
    rows = pd.DataFrame([row for ep in references for row in rq.energy_rows(ep)])
    assert rows.groupby("episode", sort=False).e_end_j.mean().round(1).tolist() == [-111.7, -60.7, -64.4]
    tour = rows[rows.episode == "tour"].iloc[0]
    assert (round(tour.fst_mbit, 1), round(tour.fst_c1_mbit, 1)) == (1059.1, 1057.4)


def test_q3_ben1_sign_against_r_max_and_k_gp(run4):
    """Ben1's FST turns positive between R_max 300 and 450 and stays negative for k_gp 0.01 (its flight does
    not depend on k_gp: evaluated again and scored again agree); SCTPD and Ben2 as docs/reproduction.md."""
    table = rq.ben1_sign(run4, {"k_gp": (0.01,), "r_max": (450.0,)}).round(1)
    evaluated = table[table.flight == "evaluated"].sort_values("seed")
    logged = table[table.flight == "logged"]
    at = {(f, s): g for (f, s), g in logged.groupby(["field", "scheme"])}
    assert evaluated[evaluated.field == "r_max"].fst_mbit.tolist() == [369.8, 328.2, 363.3, 223.3, 397.6]
    assert evaluated[evaluated.field == "k_gp"].fst_mbit.tolist() == [-816.2, -930.1, -729.0, -964.9, -806.0]
    assert sorted(at["k_gp", "ben1"].fst_mbit) == sorted(evaluated[evaluated.field == "k_gp"].fst_mbit)
    assert (round(at["r_max", "ben1"].fst_mbit.min()), round(at["r_max", "ben1"].fst_mbit.max())) == (160, 521)
    assert (round(at["k_gp", "sctpd"].fst_mbit.min()), round(at["k_gp", "sctpd"].fst_mbit.max())) == (439, 797)
    assert (round(at["r_max", "ben2"].fst_mbit.min()), round(at["r_max", "ben2"].fst_mbit.max())) == (1335, 1374)
    assert evaluated[evaluated.field == "r_max"].home.sum() == 5
    assert "the same" in rq.ben1_report(table).splitlines()[1]


@pytest.mark.parametrize("where", ["missing", "empty"])
def test_bad_folder_is_one_line_and_exit_code_2(tmp_path, capsys, where):
    folder = tmp_path / where
    if where == "empty":
        folder.mkdir()
    assert rq.main(["energy", "--data", str(folder)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.count("\n") == 1 and out.err.startswith(f"error: {folder}: ")
