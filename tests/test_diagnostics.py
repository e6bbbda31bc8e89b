"""The critic-fit diagnostic of claim 7 (`uavsec claims --critic-fit`): the loss it reports is the learner's;
and the episode diagnostics of examples/ (user_service.py, reward_terms.py, jam_separation.py,
noisy_return.py) against an evaluation's summary and log; accel_penalty.py against the physics and the critics."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from conftest import REPO, TINY, cli_in_process as run_cli, module_from_file
from uavsec.config import load_config
from uavsec.env.core import SecureUavEnv
from uavsec.learner.diagnostics import critic_fit
from uavsec.model.scenario import build_scenario
from uavsec.stages.train import make_learner


def filled_learner(n: int = 200, seed: int = 0):
    """A fresh learner and a buffer of ``n`` random transitions: every 10th is an agent's last step,
    and agent 0 is inactive in every 7th."""
    cfg = load_config(None, TINY)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    agent, buffer = make_learner(cfg, env)
    rng = np.random.default_rng(seed)
    A, D = env.num_agents, env.obs_dim
    for k in range(n):
        active = np.ones(A)
        active[0] = 0.0 if k % 7 == 0 else 1.0
        buffer.add(rng.normal(size=(A, D)), rng.uniform(-1, 1, (A, 3)), rng.normal(size=A),
                   rng.normal(size=(A, D)), np.full(A, float(k % 10 == 9)), active)
    return agent, buffer


def test_total_is_the_loss_the_learner_minimises():
    """critic_step returns, per agent, the active-weighted mean squared TD error it steps on (computed
    before its Adam step): the diagnostic's total over the same batch must be that number."""
    agent, buffer = filled_learner()
    batch = buffer.latest(len(buffer))
    fits = critic_fit(agent, batch)
    loss = agent.critic_step(batch)
    np.testing.assert_allclose([f.mean_sq_td_error for f in fits], loss.numpy(), rtol=1e-5)
    assert fits[0].transitions == 200 - len(range(0, 200, 7)) and fits[1].transitions == 200
    assert all(0.0 < f.terminal_share < 1.0 and f.unexplained > 0 for f in fits)


def test_terminal_share_by_hand():
    """The share of the squared error from last steps, and 1 - R^2 of the others, by hand on agent 0,
    which is inactive in every 7th transition (those count nowhere)."""
    agent, buffer = filled_learner(seed=1)
    batch = buffer.latest(len(buffer))
    with torch.no_grad():
        y = agent.td_target(batch)[0].numpy()
        err2 = (agent.critic(batch.obs, batch.act)[0].numpy() - y) ** 2
    act, done = batch.active[:, 0].numpy() > 0, batch.done[:, 0].numpy() > 0
    fit = critic_fit(agent, batch)[0]
    assert fit.terminal_share == pytest.approx(err2[act & done].sum() / err2[act].sum(), rel=1e-5)
    boot = act & ~done
    assert fit.unexplained == pytest.approx(err2[boot].mean() / y[boot].var(), rel=1e-4)


def test_empty_batch_is_nan_not_an_error():
    agent, buffer = filled_learner(n=0)
    assert all(f.transitions == 0 and np.isnan(f.unexplained) for f in critic_fit(agent, buffer.latest(0)))


def test_cli_on_a_trained_run(tiny_run, monkeypatch, capsys):
    code, out, err = run_cli(["claims", "--run", f"sctpd={tiny_run}", "--critic-fit"], monkeypatch, capsys)
    assert code == 0, err
    rows = [line for line in out.splitlines() if line.startswith("| sctpd |")]
    assert [r.split(" | ")[2] for r in rows] == ["D1", "D2", "J"] and all(" | 2 | " in r for r in rows)


OPTIMISED = REPO / "figures" / "paper5" / "data" / "optimised"   # the committed optimised plan's evaluation


def _example(name: str):
    """The script examples/NAME.py as a module."""
    return module_from_file(REPO / "examples" / f"{name}.py")


def test_reward_terms_add_up_to_the_evaluations_cumulative_reward():
    """examples/reward_terms.py flies the optimised plan's log again and sums each term: the per-agent totals
    average to the avg_cum_reward its evaluation accumulated, and the FST is the logged one."""
    table = _example("reward_terms").reward_terms_of(str(OPTIMISED))
    summary = json.loads((OPTIMISED / "summary.json").read_text())
    terms = table[["energy", "return_dist", "arrival", "secrecy", "accel", "distance"]].sum(axis=1)
    np.testing.assert_allclose(terms, table.total, rtol=1e-12)
    assert table.total.mean() == pytest.approx(summary["avg_cum_reward"], rel=1e-9)
    assert table.fst_mbit.iloc[0] == pytest.approx(summary["fst_mbit"], rel=1e-9)
    assert (table.arrival == 500.0).all() and (table.return_slots > 0).all()


def test_user_service_agrees_with_the_evaluation_summary():
    """examples/user_service.py, recomputed from the episode's MCAP, against the summary.json the
    evaluation wrote from the environment's own accumulators (the optimised plan's committed episode)."""
    table = _example("user_service").user_service(str(OPTIMISED / "episode.mcap")).set_index("user")
    summary = json.loads((OPTIMISED / "summary.json").read_text())
    for user, mbit in summary["user_cum_secrecy_mbit"].items():
        assert table.cum_mbit[user] == pytest.approx(mbit, rel=1e-6)
    for d, slot in summary["latched_from_slot"].items():
        assert set(table[table.D == d].latched_from) == {slot}
    assert (table.scheduled_slots > 0).all() and table.closest_m.lt(35).all()


@pytest.mark.parametrize("name", ["user_service", "reward_terms", "jam_separation", "noisy_return", "accel_penalty"])
def test_diagnostics_refuse_a_folder_without_an_episode_in_one_line(name, tmp_path, capsys):
    assert _example(name).main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "missing" in err and err.count("\n") == 1


def test_reward_terms_score_a_flight_under_another_e0():
    """docs/reproduction.md Run 6: under E_0 = 1000 J the optimised plan's route is worth 22,258 to its D2 and
    22,127 to its D1; under its own 2000 J D1 spends 47 of its slots in return mode (Run 5)."""
    rt = _example("reward_terms")
    at_1000 = rt.reward_terms_of(str(OPTIMISED), ["scenario.e_0=1000.0"]).set_index("agent")
    assert round(at_1000.total["D2"]) == 22258 and round(at_1000.total["D1"]) == 22127
    own = rt.reward_terms_of(str(OPTIMISED)).set_index("agent")
    assert own.return_slots["D1"] == 47 and at_1000.return_slots["D1"] == 24


def test_jam_separation_recomputes_the_logged_fst_rate():
    """examples/jam_separation.py, on Run 7 seed 1's evaluation (docs/reproduction.md Run 7): J breaks C3 in
    22 slots, all with E; its recomputed FST rate at the logged point is the environment's logged one
    (eqn:4.20 from the channel functions against the env's accumulators), and in 11 of the slots keeping
    D would have cost J more reward than kappa_L = -10; the optimised plan never breaks C3."""
    js = _example("jam_separation")
    slots = js.violation_costs(str(REPO / "figures" / "run7" / "data" / "sctpd-s1"))
    assert len(slots) == 22 and slots.to_D_m.gt(50).all() and slots.to_E_m.lt(50).all()
    np.testing.assert_allclose(slots.fst_rate_logged, slots.fst_rate_env, rtol=1e-5)
    assert (slots.reward_loss > 10).sum() == 11 and round(slots.reward_loss.max(), 1) == 31.9
    assert js.violation_costs(str(OPTIMISED)).empty


RUN7_S2 = REPO / "figures" / "run7" / "data" / "sctpd-s2"


def test_noisy_return_without_noise_is_the_evaluation():
    """examples/noisy_return.py at sigma 0 flies the committed policy as `uavsec eval` did: the same FST and
    the same arrivals and J's separation violations as the evaluation's summary.json."""
    table = _example("noisy_return").noisy_flights(str(RUN7_S2), sigma=0.0, episodes=1).set_index("agent")
    summary = json.loads((RUN7_S2 / "eval" / "summary.json").read_text())
    assert table.fst_mbit.iloc[0] == pytest.approx(summary["fst_mbit"], rel=1e-6)
    assert table.home.to_dict() == {a: float(u["arrived"]) for a, u in summary["uavs"].items()}
    assert table.j_violations.iloc[0] == pytest.approx(summary["uavs"]["J"]["distance_violation"])


def test_noisy_return_is_seeded_and_the_noise_changes_the_flight():
    """The same noise seed gives the same flights; sigma 0.1 (the run's own last sigma, the default) changes
    the FST from the noiseless one."""
    nr = _example("noisy_return")
    a, b = (nr.noisy_flights(str(RUN7_S2), episodes=2, seed=3) for _ in range(2))
    pd.testing.assert_frame_equal(a, b)
    assert (a.sigma == 0.1).all()
    summary = json.loads((RUN7_S2 / "eval" / "summary.json").read_text())
    assert a.fst_mbit.iloc[0] != pytest.approx(summary["fst_mbit"], rel=1e-3)


def test_a_violating_speed_command_costs_only_kappa_a(tiny_config):
    """accel_penalty.py's premise, C7 under eqn:2: from rest, commanding 20 m/s (wanted 20 m/s^2 > a_max 5)
    moves D1 exactly as commanding 5 m/s does; the next observation and every other agent's reward are the
    same, and D1's reward is lower by kappa_A = 5."""
    env = SecureUavEnv(tiny_config, build_scenario(tiny_config))
    out = []
    for v_cmd in (20.0, 5.0):
        env.reset()
        speed = np.array([v_cmd, 3.0, 2.0])
        out.append(env.step(speed, np.array([0.5, 1.0, -2.0]), np.array([0.5, 0.5, 0.1])))
    (obs_v, rec_v), (obs_a, rec_a) = out
    np.testing.assert_array_equal(obs_v, obs_a)
    assert rec_v.accel_violation.tolist() == [True, False, False] and not rec_a.accel_violation.any()
    np.testing.assert_allclose(rec_a.reward - rec_v.reward, [5.0, 0.0, 0.0])


def test_speed_band_by_hand(tiny_config):
    """At 10 m/s the slot can reach 5-15 m/s (a_min = -5, a_max = 5, delta_t = 1): 16 and 3 m/s break C7,
    14 and 6 do not; the allowed command is the nearest one just inside the band."""
    env = SecureUavEnv(tiny_config, build_scenario(tiny_config))
    ap = _example("accel_penalty")
    violation, too_fast, allowed = ap.speed_band(env, np.full(5, 10.0), np.array([16.0, 14.0, 3.0, 6.0, 0.0]))
    assert violation.tolist() == [True, False, True, False, True]
    assert too_fast.tolist() == [True, False, False, False, False]
    np.testing.assert_allclose(allowed, [15.0, 14.0, 5.0, 6.0, 5.0], atol=2e-3)


def test_accel_penalty_reads_the_critics_directly(tiny_run):
    """On the tiny run's checkpoint: the table's Q differences are those of critic i with only agent i's
    speed command moved into the band (each agent's critic called on the whole joint action), and the
    true difference is |kappa_A| x reward_scale = 5 x 0.01."""
    ap = _example("accel_penalty")
    table = ap.critic_at_the_speed_edge(str(tiny_run), transitions=200).set_index("agent")
    env, agent, buffer, _ = ap.load_trained(str(tiny_run))
    batch = buffer.latest(200)
    v_max = env.s.v_max
    with torch.no_grad():
        act = agent.actor(batch.obs.transpose(0, 1)).transpose(0, 1)
        speed, v_cmd = batch.obs[..., -2].numpy() * v_max, (act[..., 0].numpy() + 1) * v_max / 2
        violation, _, allowed = ap.speed_band(env, speed, v_cmd)
        for i, name in enumerate(env.agents):
            rows = violation[:, i] & (batch.active[:, i].numpy() > 0)
            moved = act.clone()
            moved[:, i, 0] = torch.from_numpy(2 * allowed[:, i] / v_max - 1)
            dq = (agent.critic(batch.obs, moved)[i] - agent.critic(batch.obs, act)[i]).numpy()[rows]
            assert table.violating[name] == pytest.approx(rows.sum() / (batch.active[:, i] > 0).sum().item())
            if rows.any():
                assert table.dq_median[name] == pytest.approx(np.median(dq), abs=1e-5)
                assert table.ranks_allowed_higher[name] == pytest.approx((dq > 0).mean())
    assert table.violating.gt(0).any() and (table.dq_true == 0.05).all()
