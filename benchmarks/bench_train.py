"""Training throughput: environment slots per second of paper-size training, fp32 vs bf16, in one run.

Run:  .venv/bin/python benchmarks/bench_train.py [--slots 60] [--blocks 3]

The loop is the one of ``uavsec.stages.train.train`` (act with exploration, env step,
buffer add, one MADDPG update per slot) on the default scenario with the
paper's hyper-parameters, one thread, learning already started (the buffer
is pre-filled past ``learning_starts`` with the learner's own warm-up
transitions). The two precisions alternate in blocks of ``--slots`` slots so
that machine load hits both alike. Per slot it reports the time inside
``MADDPG.update`` and the share outside it (environment step, acting,
buffer add and sampling).
"""
from __future__ import annotations

import argparse
import os
import time

import torch

from uavsec.config import load_config
from uavsec.env import SecureUavEnv
from uavsec.model.scenario import build_scenario
from uavsec.stages.train import make_learner


class Trainer:
    """One learner and its environment, stepped slot by slot as ``uavsec train`` does."""

    def __init__(self, precision: str, seed: int = 0) -> None:
        cfg = load_config(None, [f'train.precision="{precision}"', f"seed={seed}"])
        self.env = SecureUavEnv(cfg, build_scenario(cfg))
        self.agent, self.buffer = make_learner(cfg, self.env)
        self.scale = cfg.rewards.reward_scale
        self.obs = self.env.reset()
        self.update_s = self.total_s = 0.0
        self.slots = 0

    def slot(self, learn: bool = True) -> None:
        t0 = time.perf_counter()
        lam = self.agent.act(self.obs, explore=True, uniform=not learn)
        obs, rec = self.env.step(*self.env.commands_from_actions(lam))
        self.buffer.add(self.obs, lam, rec.reward * self.scale, obs, rec.finished, rec.acting)
        self.obs = self.env.reset() if self.env.episode_over else obs
        if learn:
            t1 = time.perf_counter()
            self.agent.update(self.buffer.sample(self.agent.cfg.batch_size))
            self.update_s += time.perf_counter() - t1
            self.total_s += time.perf_counter() - t0
            self.slots += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=60, help="slots per timed block")
    ap.add_argument("--blocks", type=int, default=3, help="timed blocks per precision")
    args = ap.parse_args()
    torch.set_num_threads(1)
    trainers = {p: Trainer(p) for p in ("fp32", "bf16")}
    for tr in trainers.values():
        while len(tr.buffer) < tr.agent.cfg.learning_starts:   # the warm-up, untimed
            tr.slot(learn=False)
        for _ in range(3):
            tr.slot()                                           # first updates (allocations), untimed
        tr.update_s = tr.total_s = 0.0
        tr.slots = 0
    print(f"torch {torch.__version__}, 1 thread, AMX tiles: {torch.cpu._is_amx_tile_supported()}, "
          f"load average {os.getloadavg()[0]:.2f}")
    for _ in range(args.blocks):
        for tr in trainers.values():
            for _ in range(args.slots):
                tr.slot()
    rate = {}
    for p, tr in trainers.items():
        rate[p] = tr.slots / tr.total_s
        print(f"{p}: {rate[p]:6.2f} slots/s  {1e3 * tr.total_s / tr.slots:7.1f} ms/slot, of which update "
              f"{1e3 * tr.update_s / tr.slots:7.1f} ms; outside the update {100 * (1 - tr.update_s / tr.total_s):.1f}%")
    print(f"bf16 / fp32 slots per second: {rate['bf16'] / rate['fp32']:.2f} (target >= 1.8 on an AMX CPU); "
          f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
