"""The jamming-gain map (issue 14): same sums as uavsec.model.channel and as the logged episode, the
figure and its CSV, and the CLI's one-line errors."""
from __future__ import annotations


import numpy as np
import pandas as pd
import pytest
from conftest import cli_in_process

from uavsec.model import channel
from uavsec.config import load_config, to_toml
from uavsec.stages.evaluate import evaluate_plan
from uavsec.runfiles.export import episode_tables
from uavsec.stages.plan_csv import write_plan_csv
from uavsec.stages.tours import nearest_user_tour
from uavsec.plots.jamgain import SlotState, allowed, jamgain, slot_gain, slot_states, sum_secrecy
from uavsec.model.scenario import build_scenario

SHORT = ["scenario.e_max=2500.0"]


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """A short logged tour episode with J, in an evaluation folder with its config.toml."""
    out = tmp_path_factory.mktemp("tour")
    cfg = load_config(None, SHORT)
    scenario = build_scenario(cfg)
    plan = write_plan_csv(nearest_user_tour(cfg, scenario), out / "plan.csv")
    evaluate_plan(cfg, plan, out, clustering=scenario.clustering)
    (out / "config.toml").write_text(to_toml(cfg))
    return out, cfg


def test_sum_secrecy_matches_the_channel_functions():
    cfg = load_config(None, [])
    chan = channel.ChannelParams.from_config(cfg.scenario)
    rng = np.random.default_rng(1)
    users = rng.uniform(0, 510, (6, 2))
    st = SlotState(7, rng.uniform(0, 510, (2, 2)), np.array([1.0, 0.6]), np.array([4, 1]), rng.uniform(0, 510, 2),
                   users, None, 0.0)
    pts, powers = rng.uniform(0, 510, (5, 2)), np.array([0.0, 0.13, 0.3])
    table = sum_secrecy(st, chan, pts, powers)
    for g in range(pts.shape[0]):
        for p_i, p in enumerate(powers):
            g_du = channel.a2g_gain(np.linalg.norm(st.d_pos[:, None] - users[None], axis=-1), chan)
            g_ju = channel.a2g_gain(np.linalg.norm(users - pts[g], axis=1), chan)
            g_de = channel.a2a_gain(np.linalg.norm(st.d_pos - st.eve, axis=1), chan)
            g_je = channel.a2a_gain(np.linalg.norm(pts[g] - st.eve), chan)
            sec = channel.secrecy_rates(channel.user_rates(st.d_power, g_du, p, g_ju, chan),
                                        channel.eavesdropper_rates(st.d_power, g_de, p, g_je, chan))
            assert table[p_i, g] == pytest.approx(sec[[0, 1], st.scheduled].sum(), rel=1e-10)


def test_logged_j_reproduces_the_logged_secrecy_rates(episode):
    out, cfg = episode
    t = episode_tables(out / "episode.mcap")
    states = slot_states(t["uav_slots"], t["user_slots"])
    uav = t["uav_slots"]
    for n, st in states.items():
        logged = uav[(uav["slot"] == n) & uav["uav"].str.startswith("D")]["secrecy_rate_mbps"].fillna(0.0).sum()
        sg = slot_gain(st, cfg, np.array([[0.0, 0.0]]))
        assert sg.logged_sum == pytest.approx(logged, rel=1e-9, abs=1e-9), n
        assert sg.baseline + sg.logged_gain == pytest.approx(sg.logged_sum)


def test_best_gain_is_never_negative_and_respects_the_separation(episode):
    out, cfg = episode
    t = episode_tables(out / "episode.mcap")
    st = slot_states(t["uav_slots"], t["user_slots"])[5]
    xs = np.arange(0.0, 511.0, 15.0)
    pts = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2)
    sg = slot_gain(st, cfg, pts)
    ok = allowed(st, pts, cfg.scenario.min_distance)
    assert np.isnan(sg.gain[~ok]).all() and (sg.gain[ok] >= -1e-12).all()
    assert (np.linalg.norm(pts[ok] - st.eve, axis=1) >= 50.0).all()


def test_figure_and_curve_are_written(episode, tmp_path):
    out, _ = episode
    paths = jamgain(out, tmp_path, 4, formats=("png",))
    assert {p.name for p in paths} == {"jamgain.png", "jamgain.csv"}
    curve = pd.read_csv(tmp_path / "jamgain.csv")
    assert list(curve["slot"]) == sorted(curve["slot"]) and (curve["best_gain_mbps"] >= 0).all()


def test_cli(episode, tmp_path, monkeypatch, capsys):
    out, _ = episode
    code, _, err = cli_in_process(["plot", "jamgain", "--episode", str(out), "--slot", "3", "--out", str(tmp_path),
                      "--format", "png"], monkeypatch, capsys)
    assert code == 0, err
    assert (tmp_path / "jamgain.png").exists()
    code, _, err = cli_in_process(["plot", "jamgain", "--episode", str(out), "--slot", "999", "--out", str(tmp_path / "x")],
                     monkeypatch, capsys)
    assert code == 2 and err.count("\n") == 1 and "--slot 999" in err
    code, _, err = cli_in_process(["plot", "jamgain", "--episode", str(tmp_path / "nothing"), "--out", str(tmp_path / "y")],
                     monkeypatch, capsys)
    assert code == 2 and err.count("\n") == 1 and "episode.mcap" in err
