"""Property-based tests (hypothesis) of the channel, energy and fairness functions, and edge
scenarios that must run without a crash or a NaN (issue 5, "Robust physics at the edges")."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from uavsec.model import channel, fairness
from uavsec.config import load_config
from uavsec.model.energy import PropulsionModel, residual_energy
from uavsec.env import SecureUavEnv
from uavsec.model.scenario import build_scenario

CFG = load_config(None, [])
CH = channel.ChannelParams.from_config(CFG.scenario)
PROP = PropulsionModel.from_config(CFG.scenario)
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

distances = st.floats(0.0, 1e6, allow_nan=False)
powers = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def links(draw, max_uavs=4, max_users=12):
    """Powers (M,), D->U horizontal distances (M, K), J's power and distances, D->E and J->E distances."""
    m = draw(st.integers(1, max_uavs))
    k = draw(st.integers(1, max_users))
    p = draw(hnp.arrays(float, m, elements=powers))
    h_du = draw(hnp.arrays(float, (m, k), elements=distances))
    p_j = draw(st.floats(0.0, 0.3))
    h_ju = draw(hnp.arrays(float, k, elements=distances))
    h_de = draw(hnp.arrays(float, m, elements=distances))
    h_je = draw(distances)
    return p, h_du, p_j, h_ju, h_de, h_je


@FAST
@given(links())
def test_rates_finite_nonnegative_and_secrecy_below_user_rate(link):
    p, h_du, p_j, h_ju, h_de, h_je = link
    r_u = channel.user_rates(p, channel.a2g_gain(h_du, CH), p_j, channel.a2g_gain(h_ju, CH), CH)
    r_e = channel.eavesdropper_rates(p, channel.a2a_gain(h_de, CH), p_j, channel.a2a_gain(np.array(h_je), CH), CH)
    sec = channel.secrecy_rates(r_u, r_e)
    for r in (r_u, r_e, sec):
        assert np.isfinite(r).all() and (r >= 0).all()
    assert (sec <= r_u).all()
    # zero power gives zero rate, to the user and to E
    assert (r_u[p == 0] == 0).all() and (r_e[p == 0] == 0).all()


@FAST
@given(hnp.arrays(float, st.integers(1, 30), elements=distances))
def test_gains_are_physical(h):
    g = channel.a2g_gain(h, CH)
    assert np.isfinite(g).all() and (g > 0).all() and (g <= 1).all()
    assert (np.diff(g[np.argsort(h, kind="stable")]) <= 1e-30).all()  # farther never stronger
    p_los = channel.los_probability(h, CH)
    assert ((p_los > 0) & (p_los < 1)).all()


@FAST
@given(hnp.arrays(float, st.integers(1, 50), elements=st.floats(0.0, 100.0)))
def test_propulsion_power_finite_positive(v):
    p = PROP.power(v)
    assert np.isfinite(p).all() and (p > 0).all()
    assert (p >= PROP.power(PROP.v_min_power) - 1e-9).all()  # nothing below the minimum-power speed's


@FAST
@given(hnp.arrays(float, st.integers(1, 120), elements=st.floats(0.0, 20.0)), st.floats(1e-6, 2e4))
def test_residual_energy_non_increasing(v, e_max):
    e = residual_energy(PROP, e_max, v, 1.0)
    assert np.isfinite(e).all() and e[0] < e_max
    assert (np.diff(e) < 0).all()


@st.composite
def clustered(draw):
    m = draw(st.integers(1, 4))
    k = draw(st.integers(m, 20))
    cluster = np.concatenate([np.arange(m), draw(hnp.arrays(int, k - m, elements=st.integers(0, m - 1)))])
    rcum = draw(hnp.arrays(float, k, elements=st.one_of(st.just(0.0), st.floats(1e-6, 1e4))))
    return rcum, cluster, m


@FAST
@given(clustered())
def test_jain_index_range(case):
    rcum, cluster, m = case
    jain = fairness.jain_index(rcum, cluster, m)
    size = np.bincount(cluster, minlength=m)
    for c in range(m):
        x = rcum[cluster == c]
        if not x.any():
            assert jain[c] == 0.0
        else:
            assert 1 / size[c] - 1e-12 <= jain[c] <= 1 + 1e-12
            assert jain[c] == pytest.approx(x.sum() ** 2 / (x.size * (x * x).sum()), rel=1e-12)


@FAST
@given(clustered(), st.data())
def test_factor_and_schedule_properties(case, data):
    rcum, cluster, m = case
    latch = data.draw(hnp.arrays(bool, m))
    sec = data.draw(hnp.arrays(float, rcum.size, elements=st.floats(0.0, 30.0)))
    f = fairness.fairness_factor(rcum, latch[cluster], 150.0, 0.05)
    assert ((f >= -1) & (f <= 1)).all()
    assert (f[latch[cluster]] == 1).all()
    assert (np.sign(f[~latch[cluster]]) == np.sign(150.0 - rcum[~latch[cluster]])).all()
    active = data.draw(hnp.arrays(bool, m))
    sched = fairness.schedule(f * sec, cluster, m, active)
    for c in range(m):
        if not active[c]:
            assert sched[c] == -1
            continue
        idx = np.flatnonzero(cluster == c)
        score = (f * sec)[idx]
        assert cluster[sched[c]] == c and sched[c] == idx[np.flatnonzero(score == score.max())[0]]


# ------------------------------------------------------------------ edge scenarios (no crash, no NaN)

EDGES = {
    "M=1": ["scenario.num_uavs=1", "scenario.uav_layout=line", "scenario.num_users=4", "scenario.user_layout=random"],
    "K=M": ["scenario.num_users=2", "scenario.user_layout=random"],
    "K=60": ["scenario.num_users=60", "scenario.user_layout=random"],
    "K=60 M=4 ben1": ["scheme=ben1", "scenario.num_uavs=4", "scenario.uav_layout=line", "scenario.num_users=60",
                      "scenario.user_layout=random"],
    "zero power": ["scenario.uav_max_power=0", "scenario.jammer_max_power=0"],
    "almost no energy": ["scenario.e_max=1e-3"],
    "ben2 M=1": ["scheme=ben2", "scenario.num_uavs=1", "scenario.uav_layout=line", "scenario.num_users=3",
                 "scenario.user_layout=random"],
    # E flies along y = 0, straight over D1's and D2's start points (E-UAV distance 0 -> the 1 m guard)
    "E over the UAVs": ["scenario.eve_start=[0.0, 0.0]", "scenario.eve_end=[510.0, 0.0]"],
    # E's line passes straight over U4 (40, 320) and a user sits on E's start
    "E over a user": ["scenario.eve_start=[40.0, 0.0]", "scenario.eve_end=[40.0, 500.0]"],
    "E hovering": ["scenario.eve_start=[250.0, 250.0]", "scenario.eve_end=[250.0, 250.0]"],
}


def run_episode(overrides, policy="random", seed=0):
    cfg = load_config(None, overrides)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    rng = np.random.default_rng(seed)
    obs = env.reset()
    records = []
    while not env.episode_over:
        lam = rng.uniform(-1, 1, (env.num_agents, 3))
        if policy == "hover":
            lam[:, 0] = -1.0
        obs, rec = env.step(*env.commands_from_actions(lam))
        assert np.isfinite(obs).all()
        records.append(rec)
    return env, records


ONE_D = ["scenario.num_uavs=1", "scenario.uav_start=[[200.0, 0.0]]", "scenario.uav_end=[[200.0, 0.0]]"]


@pytest.mark.parametrize("users, latched", [("[[200.0, 0.0]]", 2), ("[[200.0, 0.0], [500.0, 500.0]]", None)])
def test_latch_slot_by_hand(users, latched):
    """A hovering D above its only user: Jain is 1 after slot 1, so the latch (eqn:4.17, on f[n-1]) is set
    from slot 2 on and every slot's FST is the D's; with a second user that is never served, Jain stays
    at 1/2 and the latch never sets."""
    from uavsec.stages.metrics import episode_summary
    n_users = users.count("[") - 1
    env, records = run_episode([*ONE_D, f"scenario.num_users={n_users}", f"scenario.user_positions={users}"], "hover")
    summary = episode_summary(env, records)
    assert summary["latched_from_slot"] == {"D1": latched}
    assert summary["fst_by_d_mbit"]["D1"] == pytest.approx(summary["fst_mbit"], rel=1e-12)
    assert summary["fst_mbit"] > 0
    from uavsec.stages.bench import bench_row
    row = bench_row("one-d", summary)   # the comparison's columns carry both
    assert row["latched_from_slot_D1"] == ("never" if latched is None else latched)
    assert row["fst_D1"] == summary["fst_by_d_mbit"]["D1"]


def finite_record(rec):
    for name in ("pos", "eve_pos", "speed", "heading", "power", "energy", "scheduled_rate", "jain", "user_secrecy",
                 "user_factor", "user_rcum", "reward"):
        assert np.isfinite(getattr(rec, name)).all(), name
    assert math.isfinite(rec.fst) and math.isfinite(rec.secrecy_throughput)
    assert ((rec.jain == 0) | ((rec.jain >= 0.0) & (rec.jain <= 1 + 1e-12))).all()
    assert (rec.user_secrecy >= 0).all()


@pytest.mark.parametrize("name", list(EDGES))
def test_edge_scenarios_run_without_nan(name):
    for policy in ("random", "hover"):
        env, records = run_episode(EDGES[name], policy)
        assert records and env.episode_over
        energy = np.stack([r.energy for r in records])
        assert (np.diff(energy, axis=0) <= 0).all()  # residual energy never increases
        for rec in records:
            finite_record(rec)
    if name == "zero power":
        assert all((r.user_secrecy == 0).all() and r.fst == 0 for r in records)
        assert (records[-1].jain == 0).all()  # all-zero throughput: Jain defined as 0
    if name == "almost no energy":
        assert len(records) == 1


def test_users_far_outside_reach_get_nothing_and_jain_is_defined():
    # users 1000 km away: a D's signal is ~1e-18 W against E's ~1e-10 W, so every secrecy rate is 0
    far = [[1e6 + 10.0 * i, 1e6] for i in range(10)]
    overrides = ["scenario.user_positions=" + str(far)]
    env, records = run_episode(overrides, "hover")
    for rec in records:
        finite_record(rec)
        assert (rec.user_secrecy == 0).all() and rec.fst == 0 and (rec.jain == 0).all()
    assert len(records) == 78


def test_energy_non_increasing_over_random_episodes():
    for seed in range(3):
        env, records = run_episode([], "random", seed)
        energy = np.stack([r.energy for r in records])
        assert (np.diff(energy, axis=0) <= 0).all()
        flying = np.stack([r.acting for r in records])[1:]
        assert (np.diff(energy, axis=0)[flying] < 0).all()  # strictly while flying
