"""Cost of one environment slot: vectorised ``SecureUavEnv.step`` against a plain Python-loop baseline.

Usage: ``.venv/bin/python benchmarks/bench_env_step.py [--steps N] [--repeats R] [--set KEY=VALUE ...]``

Times ``SecureUavEnv.step`` on the default scenario (M=2, K=10, with J) with
uniform random lambdas over many episodes, and, in the same run and with the
same commands, a straightforward per-UAV / per-user loop implementation of the
same slot physics (below: scalar ``math``, written from model.md) and the
PettingZoo wrapper's ``step``. Each repeat times every implementation once, in
turn, so load from other processes hits all of them alike; the medians and
their ratio are printed, as CPU time of this process (``time.process_time``:
on a shared machine wall time also counts the time other processes hold the
core) and as wall time. Before timing, the baseline is checked to produce the
same observations and rewards as the environment (so the ratio compares like
with like).
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uavsec.config import load_config  # noqa: E402
from uavsec.env import SecureUavEnv  # noqa: E402
from uavsec.pz_env import UavSecParallelEnv  # noqa: E402
from uavsec.scenario import build_scenario  # noqa: E402


class LoopEnv:
    """The slot physics of model.md sections 2-9, one UAV and one user at a time (the baseline)."""

    def __init__(self, cfg, scenario):
        s, k = cfg.scenario, cfg.rewards
        self.s, self.k = s, k
        self.m = scenario.num_uavs
        self.jam = cfg.has_jammer
        self.fair = cfg.fair_scheduling
        self.a = self.m + (1 if self.jam else 0)
        self.users = [tuple(map(float, u)) for u in scenario.users]
        self.cluster = [int(c) for c in scenario.clustering.cluster_of]
        self.start = [tuple(map(float, p)) for p in scenario.uav_start] + (
            [tuple(map(float, scenario.jammer_start))] if self.jam else [])
        self.end = [tuple(map(float, p)) for p in scenario.uav_end] + (
            [tuple(map(float, scenario.jammer_end))] if self.jam else [])
        self.p_max = [s.uav_max_power] * self.m + ([s.jammer_max_power] if self.jam else [])
        self.members = [[u for u, c in enumerate(self.cluster) if c == mm] for mm in range(self.m)]
        self.c_max = max(len(x) for x in self.members)
        self.fspl_const = 20 * math.log10(s.carrier_hz) + 20 * math.log10(4 * math.pi / 3e8)
        self.beta0 = 10 ** (s.beta0_db / 10)
        self.noise = 10 ** ((s.noise_dbm_per_hz - 30) / 10) * s.bandwidth_hz
        self.b_mhz = s.bandwidth_hz / 1e6
        self.v_mr, self.p_mr = self._max_range()
        self.reset()

    def propulsion(self, v: float) -> float:
        s = self.s
        blade = s.p_blade * (1 + 3 * v * v / s.u_tip ** 2)
        induced = s.p_induced * math.sqrt(math.sqrt(1 + v ** 4 / (4 * s.v0_hover ** 4)) - v * v / (2 * s.v0_hover ** 2))
        return blade + induced + 0.5 * s.d0_drag * s.rho_air * s.solidity * s.rotor_area * v ** 3

    def _max_range(self) -> tuple[float, float]:
        from scipy.optimize import minimize_scalar
        v = minimize_scalar(lambda x: self.propulsion(x) / x, bounds=(0.5, 60.0), method="bounded",
                            options={"xatol": 1e-8}).x
        return float(v), self.propulsion(float(v))

    def a2g_gain(self, horizontal: float) -> float:
        s = self.s
        d = max(math.hypot(horizontal, s.altitude), 1.0)
        theta = math.degrees(math.asin(min(s.altitude / d, 1.0)))
        p_los = 1 / (1 + s.eta_a * math.exp(-s.eta_b * (theta - s.eta_a)))
        loss = 20 * math.log10(d) + self.fspl_const + (s.eta_los_db - s.eta_nlos_db) * p_los + s.eta_nlos_db
        return 10 ** (-loss / 10)

    def a2a_gain(self, horizontal: float) -> float:
        d = max(horizontal, 1.0)
        return self.beta0 / (d * d)

    def reset(self):
        s = self.s
        self.slot = 0
        self.pos = [list(p) for p in self.start]
        self.speed = [0.0] * self.a
        self.energy = [s.e_max] * self.a
        self.active = [True] * self.a
        self.rcum = [0.0] * len(self.users)
        self.latch = [False] * self.m
        self.jain = [0.0] * self.m
        self.dist_end = [math.dist(self.pos[i], self.end[i]) for i in range(self.a)]
        self.eve = list(self.s.eve_start)
        return self.observe()

    def observe(self):
        s, obs = self.s, []
        flat = [c / s.area_size for p in self.pos for c in p] + [c / s.area_size for c in self.eve]
        for i in range(self.a):
            rc = [self.rcum[u] / s.r_max for u in self.members[i]] if i < self.m else []
            rc += [0.0] * (self.c_max - len(rc))
            obs.append(flat + rc + [self.dist_end[i] / s.area_size, self.speed[i] / s.v_max, self.energy[i] / s.e_max])
        return obs

    def step(self, speed_cmd, heading, power):
        s, k = self.s, self.k
        dt, m, a = s.slot_s, self.m, self.a
        self.slot += 1
        acting = list(self.active)
        accel_v, p, prop = [False] * a, [0.0] * a, [0.0] * a
        for i in range(a):  # kinematics (eqn:1, eqn:2) and energy (eqn:4.14, eqn:4.15)
            if not acting[i]:
                self.speed[i] = 0.0
                prop[i] = self.propulsion(0.0)
                continue
            v_cmd = min(max(speed_cmd[i], 0.0), s.v_max)
            wanted = (v_cmd - self.speed[i]) / dt
            accel_v[i] = wanted < s.a_min or wanted > s.a_max
            acc = min(max(wanted, s.a_min), s.a_max)
            travel = self.speed[i] * dt + 0.5 * acc * dt * dt
            self.pos[i][0] += travel * math.cos(heading[i])
            self.pos[i][1] += travel * math.sin(heading[i])
            self.speed[i] = min(max(self.speed[i] + acc * dt, 0.0), s.v_max)
            prop[i] = self.propulsion(self.speed[i])
            self.energy[i] -= prop[i] * dt
            p[i] = min(max(power[i], 0.0), self.p_max[i])
        (x0, y0), (x1, y1) = s.eve_start, s.eve_end
        length = math.hypot(x1 - x0, y1 - y0)
        trav = min(s.eve_speed * self.slot * dt, length)
        self.eve = [x0 + trav * (x1 - x0) / length, y0 + trav * (y1 - y0) / length] if length else [x0, y0]
        g = [[self.a2g_gain(math.dist(self.pos[i], u)) for u in self.users] for i in range(a)]
        g_e = [self.a2a_gain(math.dist(self.pos[i], self.eve)) for i in range(a)]
        p_j = p[m] if self.jam else 0.0
        rate_e = []
        for mm in range(m):  # eqn:4.10
            interf = sum(p[i] * g_e[i] for i in range(m) if i != mm) + (p_j * g_e[m] if self.jam else 0.0)
            rate_e.append(self.b_mhz * math.log2(1 + p[mm] * g_e[mm] / (self.noise + interf)))
        sec = []
        for u, mm in enumerate(self.cluster):  # eqn:4.9, eqn:4.11
            interf = sum(p[i] * g[i][u] for i in range(m) if i != mm) + (p_j * g[m][u] if self.jam else 0.0)
            r = self.b_mhz * math.log2(1 + p[mm] * g[mm][u] / (self.noise + interf))
            sec.append(max(r - rate_e[mm], 0.0))
        self.latch = [self.latch[mm] or self.jain[mm] >= s.k_f for mm in range(m)]  # eqn:4.17
        factor = [1.0 if self.latch[self.cluster[u]] else
                  2 / (1 + math.exp(min(max((self.rcum[u] - s.r_max) * s.k_gp, -700), 700))) - 1
                  for u in range(len(self.users))]  # eqn:4.18
        fst = st = 0.0
        sched = [-1] * m
        for mm in range(m):  # eqn:4.19, ties to the lowest index
            if not acting[mm]:
                continue
            best = None
            for u in self.members[mm]:
                score = factor[u] * sec[u] if self.fair else sec[u]
                if best is None or score > best[0]:
                    best = (score, u)
            if best is not None:
                u = best[1]
                sched[mm] = u
                fst += factor[u] * sec[u] * dt
                st += sec[u] * dt
        for u in sched:
            if u >= 0:
                self.rcum[u] += sec[u] * dt
        for mm in range(m):
            xs = [self.rcum[u] for u in self.members[mm]]
            den = len(xs) * sum(x * x for x in xs)
            self.jain[mm] = sum(xs) ** 2 / den if den > 0 else 0.0
        nodes = [tuple(q) for q in self.pos] + [tuple(self.eve)]
        on = acting + [True]
        reward = [0.0] * a
        finished = [False] * a
        for i in range(a):  # eqn:4.27 - eqn:4.35
            d = math.dist(self.pos[i], self.end[i])
            dd, self.dist_end[i] = self.dist_end[i] - d, d
            if not acting[i]:
                continue
            returning = self.energy[i] <= self.p_mr * d / self.v_mr + s.e_0
            finished[i] = self.energy[i] <= 0.0 or self.slot >= s.max_slots
            close = any(j != i and on[j] and math.dist(nodes[i], nodes[j]) < s.min_distance for j in range(a + 1))
            r = -k.kappa_ec * prop[i] * dt
            r += (k.kappa_rd1 * dd + k.kappa_rd2 / (1 + k.kappa_rd3 * d)) if returning else 0.0
            r += (k.kappa_ar if d <= s.arrival_radius else k.kappa_nar) if finished[i] else 0.0
            r += (k.kappa_nth if returning else k.kappa_th) * (fst if self.fair else st)
            r += k.kappa_a * accel_v[i] + k.kappa_l * close
            reward[i] = r
        self.active = [acting[i] and not finished[i] for i in range(a)]
        rec = {"slot": self.slot, "scheduled": sched, "user_secrecy": sec, "fst": fst, "reward": reward,
               "energy": list(self.energy), "jain": list(self.jain), "finished": finished}
        return self.observe(), rec

    @property
    def episode_over(self) -> bool:
        return not any(self.active)


def commands(env: SecureUavEnv, steps: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [env.commands_from_actions(rng.uniform(-1, 1, (env.num_agents, 3))) for _ in range(steps)]


def check_baseline(env: SecureUavEnv, loop: LoopEnv, cmds) -> float:
    """Worst relative difference of observations and rewards over one episode (the baseline is the same physics)."""
    worst = 0.0
    env.reset()
    loop.reset()
    for c in cmds:
        if env.episode_over:
            break
        o1, r1 = env.step(*c)
        o2, r2 = loop.step(*(x.tolist() for x in c))
        for x, y in ((o1, np.array(o2)), (r1.reward, np.array(r2["reward"]))):
            worst = max(worst, float(np.max(np.abs(x - y) / (np.abs(y) + 1e-6))))
        assert r1.scheduled.tolist() == r2["scheduled"], "baseline schedules differently"
    return worst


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


def time_core(env, cmds) -> Clock:
    env.reset()
    with Clock(len(cmds)) as clk:
        for c in cmds:
            if env.episode_over:
                env.reset()
            env.step(*c)
    return clk


def time_loop(loop: LoopEnv, cmds) -> Clock:
    cmds = [tuple(x.tolist() for x in c) for c in cmds]
    loop.reset()
    with Clock(len(cmds)) as clk:
        for c in cmds:
            if loop.episode_over:
                loop.reset()
            loop.step(*c)
    return clk


def time_pz(pz: UavSecParallelEnv, lams) -> Clock:
    pz.reset(seed=0)
    with Clock(len(lams)) as clk:
        for lam in lams:
            if not pz.agents:
                pz.reset()
            pz.step({a: lam[i] for i, a in enumerate(pz.possible_agents) if a in pz.agents})
    return clk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="slots per timed repeat (episodes restart as needed)")
    ap.add_argument("--repeats", type=int, default=15, help="timed repeats; medians are reported")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="config override KEY=VALUE")
    args = ap.parse_args()
    cfg = load_config(None, args.overrides)
    scenario = build_scenario(cfg)
    env = SecureUavEnv(cfg, scenario)
    loop = LoopEnv(cfg, scenario)
    pz = UavSecParallelEnv(cfg, scenario)
    cmds = commands(env, args.steps, seed=0)
    lams = np.random.default_rng(0).uniform(-1, 1, (args.steps, env.num_agents, 3)).astype(np.float32)
    worst = check_baseline(env, loop, cmds)
    res: dict[str, list[Clock]] = {"core": [], "loop": [], "pz": []}
    for _ in range(args.repeats):
        res["core"].append(time_core(env, cmds))
        res["loop"].append(time_loop(loop, cmds))
        res["pz"].append(time_pz(pz, lams))
    cpu = {k: statistics.median(c.cpu for c in v) for k, v in res.items()}
    wall = {k: statistics.median(c.wall for c in v) for k, v in res.items()}
    print(f"scenario: M={env.num_d} K={env.num_users} agents={','.join(env.agents)} scheme={cfg.scheme}; "
          f"{args.repeats} repeats x {args.steps} slots of random actions; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    print(f"baseline agrees with SecureUavEnv: worst relative difference {worst:.1e} (obs, rewards; same schedule)")
    print("us per slot, median over repeats:   CPU time   wall time")
    for key, name in (("core", "SecureUavEnv.step"), ("loop", "Python-loop baseline"), ("pz", "UavSecParallelEnv.step")):
        print(f"  {name:32s} {cpu[key]:9.1f} {wall[key]:11.1f}")
    print(f"  (wrapper overhead {cpu['pz'] - cpu['core']:.1f} us CPU)")
    print(f"speed-up of the vectorised step over the loop baseline: {cpu['loop'] / cpu['core']:.1f}x CPU time, "
          f"{wall['loop'] / wall['core']:.1f}x wall time")

if __name__ == "__main__":
    main()
