"""Cost of one environment slot, as its share of a training slot.

Usage: ``.venv/bin/python benchmarks/bench_env_step.py [--slots N] [--env-slots N] [--threads T] [--set KEY=VALUE ...]``

In one run, on the default scenario (M=2, K=10, with J; paper learner sizes: batch 512,
hidden 256-128-64):

1. ``SecureUavEnv.step`` alone, on uniform random lambdas over many episodes, and the
   PettingZoo wrapper's ``step`` on the same lambdas (microseconds per slot);
2. ``--slots`` slots of the training loop exactly as :func:`uavsec.stages.train.train` runs it
   (``agent.act`` -> ``env.step`` -> ``buffer.add`` -> ``agent.step_update``, after the replay
   learner's warm-up, so every slot updates every agent), timing ``env.step`` inside it.

Printed: both as CPU time of this process (``time.process_time``: on a shared machine wall
time also counts the time other processes hold the core) and wall time, and the env step's
share of a training slot. The learner is used only through the calls ``train`` makes, so the
benchmark follows the learner's update whatever its internals.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uavsec.config import load_config  # noqa: E402
from uavsec.env import SecureUavEnv  # noqa: E402
from uavsec.env.pz_env import UavSecParallelEnv  # noqa: E402
from uavsec.model.scenario import build_scenario  # noqa: E402
from uavsec.stages.train import make_learner  # noqa: E402


class Clock:
    """Wall time and this process's CPU time of a block, in microseconds per slot."""

    def __init__(self, n: int):
        self.n = n

    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = (time.perf_counter() - self.w) / self.n * 1e6
        self.cpu = (time.process_time() - self.c) / self.n * 1e6


def time_env(env: SecureUavEnv, lams: np.ndarray) -> Clock:
    cmds = [env.commands_from_actions(lam) for lam in lams]
    env.reset()
    with Clock(len(cmds)) as clk:
        for c in cmds:
            if env.episode_over:
                env.reset()
            env.step(*c)
    return clk


def time_pz(pz: UavSecParallelEnv, lams: np.ndarray) -> Clock:
    pz.reset(seed=0)
    with Clock(len(lams)) as clk:
        for lam in lams:
            if not pz.agents:
                pz.reset()
            pz.step({a: lam[i] for i, a in enumerate(pz.possible_agents) if a in pz.agents})
    return clk


def fill_buffer(env: SecureUavEnv, agent, buffer, scale: float, rng: np.random.Generator) -> None:
    """Random-action transitions until learning has started (so every timed slot updates)."""
    obs = env.reset()
    while agent.warming_up(buffer):
        lam = rng.uniform(-1.0, 1.0, (env.num_agents, 3))
        next_obs, rec = env.step(*env.commands_from_actions(lam))
        buffer.add(obs, lam, rec.reward * scale, next_obs, rec.finished, rec.acting)
        obs = env.reset() if env.episode_over else next_obs


def time_training(env: SecureUavEnv, agent, buffer, slots: int, scale: float) -> tuple[Clock, float, float]:
    """``slots`` slots of train()'s inner loop: (whole-slot clock, env.step CPU and wall us per slot)."""
    obs = env.reset()
    env_cpu = env_wall = 0.0
    with Clock(slots) as clk:
        for _ in range(slots):
            lam = agent.act(obs, explore=True)
            cmd = env.commands_from_actions(lam)
            w, c = time.perf_counter(), time.process_time()
            next_obs, rec = env.step(*cmd)
            env_wall += time.perf_counter() - w
            env_cpu += time.process_time() - c
            buffer.add(obs, lam, rec.reward * scale, next_obs, rec.finished, rec.acting)
            agent.step_update(buffer)
            obs = env.reset() if env.episode_over else next_obs
    return clk, env_cpu / slots * 1e6, env_wall / slots * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=200, help="timed training slots (each with a learner update)")
    ap.add_argument("--env-slots", type=int, default=2000, help="slots per timed repeat of the env step alone")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the env-alone timing; medians are reported")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (see benchmarks/README.md: Threads)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="config override KEY=VALUE")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = load_config(None, args.overrides)
    env = SecureUavEnv(cfg, build_scenario(cfg))
    pz = UavSecParallelEnv(cfg, env.scenario)
    lams = np.random.default_rng(0).uniform(-1, 1, (args.env_slots, env.num_agents, 3))
    alone = [(time_env(env, lams), time_pz(pz, lams.astype(np.float32))) for _ in range(args.repeats)]
    torch.manual_seed(cfg.seed)
    agent, buffer = make_learner(cfg, env)
    scale = cfg.rewards.reward_scale
    fill_buffer(env, agent, buffer, scale, np.random.default_rng(1))
    slot, env_cpu, env_wall = time_training(env, agent, buffer, args.slots, scale)
    core_cpu, core_wall = (statistics.median(getattr(a[0], k) for a in alone) for k in ("cpu", "wall"))
    pz_cpu = statistics.median(a[1].cpu for a in alone)
    print(f"scenario: M={env.num_d} K={env.num_users} agents={','.join(env.agents)} scheme={cfg.scheme}; "
          f"batch {cfg.train.batch_size}, torch threads {args.threads}, device {cfg.train.device}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("                                        CPU time   wall time")
    print(f"  SecureUavEnv.step alone (us/slot)    {core_cpu:9.1f} {core_wall:11.1f}")
    print(f"  UavSecParallelEnv.step (us/slot)     {pz_cpu:9.1f}")
    print(f"  training slot (ms/slot)              {slot.cpu / 1e3:9.2f} {slot.wall / 1e3:11.2f}")
    print(f"  env.step inside it (us/slot)         {env_cpu:9.1f} {env_wall:11.1f}")
    print(f"env step share of a training slot: {100 * env_cpu / slot.cpu:.2f} % CPU time, "
          f"{100 * env_wall / slot.wall:.2f} % wall time")


if __name__ == "__main__":
    main()
