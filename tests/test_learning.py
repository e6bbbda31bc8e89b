"""A learning test that can fail: MADDPG must find users the untrained policy flies away from.

One UAV (Ben2, no jammer) starts at (200, 0); its two users are 180 m to the
west. The untrained actor outputs lambda ~ 0, i.e. heading 0 (east), so it
flies away and earns no secrecy throughput; a random policy dithers near the
start (E's rate beats the users'). Only shaping-free FST reward is kept
(kappa_ec = kappa_ar = kappa_nar = kappa_rd* = 0), so the only way to a high
FST is to learn to fly west.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uavsec.stages.bench import learned_policy
from uavsec.config import load_config
from uavsec.env import SecureUavEnv
from uavsec.stages.metrics import episode_metrics, run_episode
from uavsec.model.scenario import build_scenario
from uavsec.stages.train import train

SCENARIO = ['scheme="ben2"', "scenario.num_uavs=1", "scenario.num_users=2", "scenario.uav_start=[[200.0, 0.0]]",
            "scenario.uav_end=[[200.0, 0.0]]", "scenario.user_positions=[[20.0, 0.0], [20.0, 40.0]]",
            "scenario.e_max=3000.0", "rewards.kappa_ar=0.0", "rewards.kappa_nar=0.0", "rewards.kappa_rd1=0.0",
            "rewards.kappa_rd2=0.0", "rewards.kappa_ec=0.0", "train.batch_size=64", "train.buffer_size=5000",
            "train.hidden=[64, 64]", "train.checkpoint_every=100", "train.tau=0.05", "train.threads=1",
            "train.episodes=30", "train.learning_starts=300"]


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_learner_beats_random_policy(tmp_path: Path, precision: str) -> None:
    cfg = load_config(None, [*SCENARIO, f'train.precision="{precision}"'])
    run = train(cfg, tmp_path / "run", progress=False)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    learned = episode_metrics(env, run_episode(env, learned_policy(run, env)))["fst_mbit"]
    rng = np.random.default_rng(0)
    random_fst = [episode_metrics(env, run_episode(
        env, lambda o: env.commands_from_actions(rng.uniform(-1, 1, (1, 3)))))["fst_mbit"] for _ in range(5)]
    early = pd.read_csv(run / "metrics.csv")["fst_mbit"].iloc[:3]
    # the assertion discriminates: the same agents before learning (first episodes) earn ~nothing
    assert early.max() < 20.0
    assert learned > 60.0, f"learned FST {learned:.1f} Mbit"
    assert learned > 5 * max(np.mean(random_fst), 1.0)
