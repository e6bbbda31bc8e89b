"""examples/speed_schedule.py against docs/reproduction.md's rows 7a, 8a, 8b, 8c (Run 4's SCTPD evaluations)."""
from __future__ import annotations

import pytest

from conftest import REPO, module_from_file

script = module_from_file(REPO / "examples" / "speed_schedule.py")


@pytest.fixture(scope="module")
def episodes() -> list:
    """The five committed Run 4 SCTPD evaluations, seeds 0-4."""
    return [script.load_episode(path) for path in script.DEFAULT_EPISODES]


@pytest.fixture(scope="module")
def run4(episodes) -> dict:
    """The script's three tables of :func:`episodes`, indexed by (episode, D)."""
    tables = script.tables(episodes)
    return {name: t.set_index(["episode", "D"]) for name, t in tables.items()}


def test_seed4_d1_speed_by_distance_to_the_nearest_unserved_user(run4):
    """7a: seed 4 D1, median 10.9 / 11.8 / 14.2 m/s within 20, 20-50, 50-100 m; Spearman +0.65; at least
    15 m/s (top 16.7) only in slots 28-29 and 71-76."""
    row = run4["speed"].loc[("sctpd-s4", "D1")]
    assert [round(row[f"v{b}"], 1) for b in ("<20", "20-50", "50-100")] == [10.9, 11.8, 14.2]
    assert round(row.rho, 2) == 0.65
    assert row.fast_slots == "28-29,71-76" and round(row.top, 1) == 16.7
    d1 = run4["speed"].xs("D1", level="D")
    assert d1.n.between(77, 78).all() and d1.home_n.between(18, 20).all()


@pytest.fixture(scope="module")
def flights(episodes) -> dict:
    """Each D's flight of each Run 4 SCTPD evaluation, by (seed, D)."""
    return {(seed, d): script.d_flight(ep, d) for seed, ep in enumerate(episodes) for d in ("D1", "D2")}


def test_seed0_d1_schedules_u2_three_slots_for_0_1_mbit(run4, flights):
    """8a: seed 0, D1 schedules U2 in 3 slots (one of them at rate 0), 0.1 Mbit, in 18 blocks; D1 comes no
    closer than 120 m to it, its best rate 5.1 Mbit/s."""
    u2 = script.user_schedule(flights[0, "D1"]).loc["U2"]
    assert (u2.positive + u2.at_zero, u2.positive, round(u2.mbit, 1)) == (3, 2, 0.1)
    row = run4["schedule"].loc[("sctpd-s0", "D1")]
    assert row.blocks == 18 and row.least == "U2"
    assert round(row.least_closest_m) == 120 and round(row.least_best_rate, 1) == 5.1


def test_u7_is_never_scheduled_at_a_positive_rate(flights):
    """8b: on no seed does D2 schedule U7 at a positive rate; U7 ends with 0 Mbit, "scheduled" at rate 0 in the
    last 19 and 17 slots on seeds 0 and 2 only."""
    u7 = {seed: script.user_schedule(flights[seed, "D2"]).loc["U7"] for seed in range(5)}
    assert all(u.positive == 0 and u.mbit == 0 for u in u7.values())
    assert [u.at_zero for u in u7.values()] == [19, 0, 17, 0, 0]


def test_d1_service_runs_peak_inside_30_of_40(run4):
    """8c: over seeds 0-4, D1's rate peaks inside 30 of 40 service runs, within a slot of the closest
    approach in 25; seed 4: all 7 inside, Spearman median -0.90."""
    d1 = run4["service"].xs("D1", level="D")
    assert (d1.runs.sum(), d1.interior.sum(), d1.at_closest.sum()) == (40, 30, 25)
    s4 = d1.loc["sctpd-s4"]
    assert (s4.runs, s4.interior, round(s4.rho_med, 2)) == (7, 7, -0.90)


@pytest.mark.parametrize("arg", ["no/such/run", "README.md"])
def test_a_bad_path_is_one_error_line_and_exit_code_2(arg, capsys):
    assert script.main([str(REPO / arg)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 1 and captured.err.startswith("error: ")
