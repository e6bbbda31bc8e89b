"""The eight claims of the reproduction check on hand-made metrics tables with known answers."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from uavsec.stages.claims import Claim, claims_markdown, claims_report, evaluate_claims, evaluate_claims_per_seed

N = 100  # episodes; first / last 10% = 10 episodes


def table(scheme: str, **over) -> pd.DataFrame:
    """A metrics table for which every claim holds; ``over`` replaces columns (arrays or scalars)."""
    ep = np.arange(N)
    late = ep >= N // 2
    agents = ["D1", "D2"] + ([] if scheme == "ben2" else ["J"])
    base = {"sctpd": dict(sec=600.0, fair=0.9, fst=900.0), "ben1": dict(sec=800.0, fair=0.6, fst=-300.0),
            "ben2": dict(sec=500.0, fair=0.85, fst=700.0)}[scheme]
    cols = {"episode": ep, "slots": 95, "avg_cum_reward": 0.0, "avg_cum_secrecy_mbit": base["sec"],
            "avg_fairness": base["fair"], "fst_mbit": base["fst"], "total_secrecy_mbit": 900.0, "avg_speed": 11.0}
    for a in agents:
        cols[f"actor_loss_{a}"] = -5.0
        cols[f"critic_loss_{a}"] = 100.0 * np.exp(-ep / 10.0)  # final ~ 0.01% of its peak
        cols[f"accel_violation_{a}"] = np.where(late, 0.05, 0.5)
        cols[f"distance_violation_{a}"] = 0.1 if a == "J" else 0.0
        cols[f"arrived_{a}"] = 1.0
        cols[f"energy_left_{a}"] = 100.0
    cols.update(over)
    return pd.DataFrame({k: np.broadcast_to(v, N) if np.ndim(v) == 0 else v for k, v in cols.items()})


def metrics(**per_scheme) -> dict[str, list[pd.DataFrame]]:
    out = {s: [table(s)] for s in ("sctpd", "ben1", "ben2")}
    out.update(per_scheme)
    return out


def held(claims: list[Claim]) -> dict[int, bool]:
    return {c.id: c.held for c in claims}


def test_all_hold_on_the_paper_like_tables():
    claims = evaluate_claims(metrics())
    assert [c.id for c in claims] == list(range(1, 9))
    assert all(c.held for c in claims), [c for c in claims if not c.held]
    ev = {c.id: c.evidence for c in claims}
    assert "Ben1 800 Mbit vs SCTPD 600 Mbit vs Ben2 500 Mbit" in ev[1]
    assert "+0.300, +0.250" in ev[2]
    assert "11.00 m/s" in ev[4]
    assert "D1 0.500 -> 0.050" in ev[5]
    assert "J 0.100" in ev[6]  # J reported, not judged
    assert "all D arrived in 100% of episodes" in ev[8] and "J in 100%" in ev[8]


# each case: (claim id, scheme to change, columns to override) -> that claim, and only it, fails
ep = np.arange(N)
FAILS = [
    (1, "ben2", {"avg_cum_secrecy_mbit": 650.0}),                     # Ben2 above SCTPD
    (1, "ben1", {"avg_cum_secrecy_mbit": 550.0}),                     # Ben1 below SCTPD
    (2, "ben2", {"avg_fairness": 0.65}),                              # only 0.05 above Ben1
    (3, "ben1", {"fst_mbit": 800.0}),                                 # Ben1 not lowest
    (3, "ben2", {"fst_mbit": 950.0}),                                 # SCTPD not highest
    (4, "sctpd", {"avg_speed": 14.0}),
    (4, "sctpd", {"avg_speed": 8.5}),
    (5, "sctpd", {"accel_violation_J": np.where(ep >= 50, 0.15, 0.5)}),  # does not fall below 0.1
    (5, "sctpd", {"accel_violation_D1": np.full(N, 0.05)}),              # never started at ~0.4-0.6
    (6, "sctpd", {"distance_violation_D2": np.where(ep >= 90, 0.05, 0.0)}),
    (7, "sctpd", {"critic_loss_D1": 100.0 * np.exp(-ep / 10.0) + 10.0}),  # final ~10% of the peak
    (7, "sctpd", {"actor_loss_J": np.full(N, 2.0)}),                      # actor loss positive
    (8, "sctpd", {"arrived_D1": np.where(ep % 5 == 0, 0.0, 1.0)}),        # 80% of episodes
]


@pytest.mark.parametrize("cid,scheme,over", FAILS)
def test_each_claim_can_fail(cid, scheme, over):
    result = held(evaluate_claims(metrics(**{scheme: [table(scheme, **over)]})))
    assert result == {i: i != cid for i in range(1, 9)}


def test_boundaries_of_the_thresholds():
    # "well above" is inclusive at 0.1; speed range [9, 13] inclusive; distance < 0.02 strict
    r = held(evaluate_claims(metrics(ben2=[table("ben2", avg_fairness=0.7)])))
    assert r[2]
    r = held(evaluate_claims(metrics(sctpd=[table("sctpd", avg_speed=13.0)])))
    assert r[4]
    r = held(evaluate_claims(metrics(sctpd=[table("sctpd", distance_violation_D1=0.02)])))
    assert not r[6]
    # arrival exactly 90% holds
    r = held(evaluate_claims(metrics(sctpd=[table("sctpd", arrived_D2=np.where(ep % 10 == 0, 0.0, 1.0))])))
    assert r[8]


def test_only_the_last_10_percent_counts():
    # a throughput ordering that is wrong for the first 90 episodes and right in the last 10
    sec = np.where(ep >= 90, 600.0, 100.0)
    assert held(evaluate_claims(metrics(sctpd=[table("sctpd", avg_cum_secrecy_mbit=sec)])))[1]
    sec = np.where(ep >= 91, 600.0, 100.0)  # episode 90 is in the last block: mean 550 still > 500
    assert held(evaluate_claims(metrics(sctpd=[table("sctpd", avg_cum_secrecy_mbit=sec)])))[1]
    sec = np.where(ep >= 95, 600.0, 100.0)  # mean of the last 10 = 350 < Ben2's 500
    assert not held(evaluate_claims(metrics(sctpd=[table("sctpd", avg_cum_secrecy_mbit=sec)])))[1]


def test_seeds_are_averaged():
    one = held(evaluate_claims(metrics(sctpd=[table("sctpd", avg_speed=8.0)])))
    assert not one[4]
    claims = evaluate_claims(metrics(sctpd=[table("sctpd", avg_speed=8.0), table("sctpd", avg_speed=14.0)]))
    assert claims[3].held and "11.00 m/s (n=2 seeds)" in claims[3].evidence


def test_missing_scheme_and_missing_losses():
    m = metrics()
    del m["ben2"]
    r = evaluate_claims(m)
    assert [c.held for c in r[:3]] == [False, False, False]
    assert r[0].evidence == "not checked: no ben2 run" and not any(c.checked for c in r[:3])
    table_md = claims_markdown(r, {0: r, 1: r})  # several seeds: the per-seed column says "-", not "0/2"
    assert "| 1 | " in table_md and "| not checked | not checked: no ben2 run | - |" in table_md
    assert all(c.checked for c in r[3:])
    assert all(c.held for c in r[3:])  # SCTPD-only claims still judged
    nan = np.full(N, np.nan)
    r = held(evaluate_claims(metrics(sctpd=[table("sctpd", critic_loss_D1=nan, actor_loss_D1=nan)])))
    assert not r[7]
    r = evaluate_claims({"ben1": [table("ben1")]})
    assert not any(c.held for c in r) and r[4].evidence == "not checked: no sctpd run"


def test_losses_nan_before_learning_starts_are_skipped():
    critic = 100.0 * np.exp(-ep / 10.0)
    critic[:3] = np.nan  # the buffer did not yet hold a batch
    assert held(evaluate_claims(metrics(sctpd=[table("sctpd", critic_loss_D1=critic)])))[7]


def test_ben2_without_j_and_other_scheme_for_4_to_8():
    claims = evaluate_claims(metrics(), scheme="ben2")
    assert all(c.held for c in claims)
    assert "J" not in claims[4].evidence and claims[4].evidence.startswith("Ben2:")


def test_markdown_table():
    md = claims_markdown(evaluate_claims(metrics(ben2=[table("ben2", avg_fairness=0.65)])))
    lines = md.strip().splitlines()
    assert lines[0] == "| # | Claim (paper, Sec. IV) | Result | Measured |"
    assert len(lines) == 10
    assert lines[3].startswith("| 2 | Fairness of SCTPD and Ben2 well above Ben1 | not held |")
    assert lines[2].split(" | ")[2] == "held"


def test_claims_per_seed_pair_seed_s_of_every_scheme():
    """Seed 0 is paper-like, seed 1 has SCTPD at 8 m/s and Ben2's fairness at Ben1's: the
    averaged speed (11.5 and 8 -> 9.75) still holds, fairness holds on seed 0 only, and a seed
    that only Ben1 has (7) checks no claim, so it counts nowhere."""
    seeds = {"sctpd": {0: table("sctpd", avg_speed=11.5), 1: table("sctpd", avg_speed=8.0)},
             "ben1": {0: table("ben1"), 1: table("ben1"), 7: table("ben1")},
             "ben2": {0: table("ben2"), 1: table("ben2", avg_fairness=0.6)}}
    per = evaluate_claims_per_seed(seeds)
    assert sorted(per) == [0, 1, 7] and not any(c.checked for c in per[7])
    assert all(c.held for c in per[0])
    assert held(per[1]) == {**{i: True for i in range(1, 9)}, 2: False, 4: False}
    md = claims_report(seeds).strip().splitlines()
    assert md[0].endswith("| Measured | Held per seed |") and md[1] == "|---|---|---|---|---|"
    assert md[3].startswith("| 2 |") and md[3].endswith("| 1/2 (seed 0) |")
    assert md[5].startswith("| 4 | Average speed") and "| held |" in md[5] and md[5].endswith("| 1/2 (seed 0) |")
    assert md[2].endswith("| 2/2 (seed 0, 1) |")
    one = claims_report({s: {0: m[0]} for s, m in seeds.items()}).splitlines()[0]
    assert one == "| # | Claim (paper, Sec. IV) | Result | Measured |"  # one seed: no per-seed column


def test_comparisons_on_the_seeds_every_scheme_has():
    """SCTPD on seeds 0 and 1, the benchmarks on seed 0 only (a sweep half-way): claims 4-8 count
    SCTPD's two seeds; claims 1-3 are judged on seed 0 alone, where SCTPD's FST (900) beats Ben2's
    (700), though its mean over both seeds (-50) would not."""
    seeds = {"sctpd": {0: table("sctpd"), 1: table("sctpd", fst_mbit=-1000.0, avg_speed=8.0)},
             "ben1": {0: table("ben1", fst_mbit=-2000.0)}, "ben2": {0: table("ben2")}}
    assert not evaluate_claims({s: list(m.values()) for s, m in seeds.items()})[2].held  # the unpaired mean
    md = claims_report(seeds).strip().splitlines()
    assert md[4].startswith("| 3 | FST") and "| held |" in md[4] and "SCTPD 900 Mbit" in md[4]
    assert "[seed 0, which every scheme has]" in md[4] and md[4].endswith("| 1/1 (seed 0) |")
    assert md[5].startswith("| 4 |") and md[5].endswith("| 1/2 (seed 0) |")   # SCTPD's seeds 0 and 1
    assert md[9].startswith("| 8 |") and md[9].endswith("| 2/2 (seed 0, 1) |")
    # no seed in common: the comparisons are not checked (not judged on unpaired means)
    apart = claims_report({"sctpd": {0: table("sctpd")}, "ben1": {1: table("ben1")}, "ben2": {2: table("ben2")}})
    assert "| 1 | Average cumulative secrecy throughput Ben1 > SCTPD > Ben2 | not checked | not checked: no seed " \
           "that every scheme has | - |" in apart


def test_claims_command_on_the_committed_runs(tmp_path):
    """`uavsec claims` reads the committed paper-profile runs (figures/data) and writes the table."""
    from pathlib import Path

    from click.testing import CliRunner

    from uavsec.cli.main import cli

    data = Path(__file__).resolve().parents[1] / "figures" / "data"
    out = tmp_path / "claims.md"
    res = CliRunner().invoke(cli, ["claims", "--runs-dir", str(data), "--out", str(out)])
    assert res.exit_code == 0, res.output
    lines = out.read_text().strip().splitlines()
    assert len(lines) == 10 and lines[0].startswith("| # | Claim")
    assert lines[3].startswith("| 2 | Fairness of SCTPD and Ben2 well above Ben1 | held |")
    assert out.read_text() in res.output
