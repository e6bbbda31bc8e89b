"""The multi-UAV secure-communication environment, vectorised over UAVs and users.

Timeline (model.md sec. 2): in slot n every agent observes o[n-1] and commands
(speed, heading, power); each UAV moves Q[n-1] -> Q[n]; communication in slot n
uses Q[n] and the powers of slot n. A UAV whose energy reaches <= 0 has
finished: it stays where it is, transmits nothing and earns no more reward.

:class:`SecureUavEnv` is the array-level core used by the learner and the
evaluators; :mod:`uavsec.pz_env` wraps it in PettingZoo's ``ParallelEnv`` API.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import channel, fairness
from .config import Config
from .energy import PropulsionModel, return_energy_threshold
from .kinematics import eavesdropper_position, kinematic_step, separation_violations
from .rewards import RewardTerms, reward_terms
from .scenario import Scenario

NUM_SCALARS = 3  # distance to end, speed, energy: the dimension-expanded inputs (model.md sec. 8)


@dataclass
class SlotRecord:
    """What happened in one slot: the numbers of the per-slot log (model.md sec. 12)."""

    slot: int
    pos: np.ndarray            # (A, 2) Q[n] of D1..DM (and J)
    eve_pos: np.ndarray        # (2,)
    speed: np.ndarray          # (A,) v[n]
    heading: np.ndarray        # (A,) commanded heading, rad
    power: np.ndarray          # (A,) transmitted power, W (0 once finished)
    energy: np.ndarray         # (A,) E[n], J
    accel_violation: np.ndarray     # (A,) bool
    distance_violation: np.ndarray  # (A,) bool
    acting: np.ndarray         # (A,) bool: the UAV was flying in this slot
    scheduled: np.ndarray      # (M,) user index per D, -1 if none
    scheduled_rate: np.ndarray  # (M,) secrecy rate of the scheduled user, Mbit/s
    jain: np.ndarray           # (M,) f_m[n], after slot n
    latch: np.ndarray          # (M,) I_m[n], used in slot n
    user_secrecy: np.ndarray   # (K,) secrecy rate from the cluster's UAV, Mbit/s
    user_factor: np.ndarray    # (K,) I_{m,u}[n]
    user_rcum: np.ndarray      # (K,) cumulative secrecy throughput after slot n, Mbit
    user_scheduled: np.ndarray  # (K,) bool
    fst: float                 # R^ins[n] (eqn:4.20), Mbit
    secrecy_throughput: float  # sum of scheduled secrecy rates * delta_t, Mbit
    reward: np.ndarray         # (A,) unscaled r_i[n] (eqn:4.35)
    terms: RewardTerms
    finished: np.ndarray       # (A,) bool: the UAV finished in this slot
    arrived: np.ndarray        # (A,) bool: within arrival_radius of its end point now


class SecureUavEnv:
    """Array-level environment. Agents are D1..DM, then J (absent in Ben2)."""

    def __init__(self, cfg: Config, scenario: Scenario):
        s = cfg.scenario
        self.cfg, self.scenario = cfg, scenario
        self.s, self.k = s, cfg.rewards
        self.num_d = scenario.num_uavs
        self.has_jammer = cfg.has_jammer
        self.fair = cfg.fair_scheduling
        self.agents = [f"D{m + 1}" for m in range(self.num_d)] + (["J"] if self.has_jammer else [])
        self.num_agents = len(self.agents)
        self.chan = channel.ChannelParams.from_config(s)
        self.prop = PropulsionModel.from_config(s)
        starts = [scenario.uav_start] + ([scenario.jammer_start[None]] if self.has_jammer else [])
        ends = [scenario.uav_end] + ([scenario.jammer_end[None]] if self.has_jammer else [])
        self.start = np.concatenate(starts).astype(float)
        self.end = np.concatenate(ends).astype(float)
        self.p_max = np.array([s.uav_max_power] * self.num_d + ([s.jammer_max_power] if self.has_jammer else []))
        self.users = scenario.users
        self.cluster_of = scenario.clustering.cluster_of
        self.num_users = self.users.shape[0]
        sizes = np.bincount(self.cluster_of, minlength=self.num_d)
        self.max_cluster = int(sizes.max())
        # (M, C_max) user index of each cluster slot, padded with K (a zero column)
        self.members = np.full((self.num_d, self.max_cluster), self.num_users)
        for m in range(self.num_d):
            idx = np.flatnonzero(self.cluster_of == m)
            self.members[m, : idx.size] = idx
        self.pos_dim = 2 * self.num_agents + 2
        self.obs_dim = self.pos_dim + self.max_cluster + NUM_SCALARS
        self.reset()

    # ------------------------------------------------------------ API
    def reset(self) -> np.ndarray:
        """Start state: every UAV at q^I with v = 0 and E = E_max; returns o[0] (A, obs_dim)."""
        a = self.num_agents
        self.slot = 0
        self.pos = self.start.copy()
        self.speed = np.zeros(a)
        self.energy = np.full(a, self.s.e_max)
        self.active = np.ones(a, dtype=bool)
        self.rcum = np.zeros(self.num_users)
        self.latch = np.zeros(self.num_d, dtype=bool)
        self.jain = np.zeros(self.num_d)
        self.dist_end = np.linalg.norm(self.pos - self.end, axis=1)
        self.eve_pos = self.scenario.eve_start.astype(float).copy()
        return self.observe()

    @property
    def episode_over(self) -> bool:
        return not self.active.any()

    def commands_from_actions(self, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tanh outputs lambda in [-1, 1]^3 -> (speed, heading, power) (model.md sec. 8)."""
        lam = np.clip(lam, -1.0, 1.0)
        return (lam[:, 0] + 1.0) * self.s.v_max / 2.0, lam[:, 1] * np.pi, (lam[:, 2] + 1.0) * self.p_max / 2.0

    def observe(self) -> np.ndarray:
        """o_m (eqn:4.24) and o_J (eqn:4.25), normalised and padded to one width (A, obs_dim).

        Columns: positions of D1..DM, J, E / area; Rcum of the own cluster / R_max
        (zero-padded to the largest cluster, zeros for J); distance to end / area;
        speed / v_max; energy / E_max.
        """
        s = self.s
        obs = np.zeros((self.num_agents, self.obs_dim))
        positions = np.concatenate((self.pos.ravel(), self.eve_pos)) / s.area_size
        obs[:, : self.pos_dim] = positions
        rc = np.append(self.rcum, 0.0)[self.members] / s.r_max
        obs[: self.num_d, self.pos_dim: self.pos_dim + self.max_cluster] = rc
        obs[:, -3] = self.dist_end / s.area_size
        obs[:, -2] = self.speed / s.v_max
        obs[:, -1] = self.energy / s.e_max
        return obs

    def step(self, speed_cmd: np.ndarray, heading: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, SlotRecord]:
        """Advance one slot with physical commands (A,) each; returns (o[n], record)."""
        s, m = self.s, self.num_d
        self.slot += 1
        acting = self.active.copy()
        # --- kinematics (eqn:1, eqn:2) and energy (eqn:4.15)
        new_pos, new_speed, accel_v = kinematic_step(self.pos, self.speed, np.clip(speed_cmd, 0.0, s.v_max),
                                                     heading, s.slot_s, s.a_min, s.a_max, s.v_max)
        self.pos = np.where(acting[:, None], new_pos, self.pos)
        self.speed = np.where(acting, new_speed, 0.0)
        prop_power = self.prop.power(self.speed)
        self.energy = np.where(acting, self.energy - prop_power * s.slot_s, self.energy)
        accel_v &= acting
        power = np.where(acting, np.clip(power, 0.0, self.p_max), 0.0)
        heading = np.where(acting, heading, 0.0)
        self.eve_pos = eavesdropper_position(self.scenario.eve_start, self.scenario.eve_end, s.eve_speed,
                                             self.slot * s.slot_s)
        # --- channel (eqn:4 - eqn:4.11): all A2G links at once, then split D / J
        to_users = self.pos[:, None, :] - self.users[None, :, :]
        gain_au = channel.a2g_gain(np.hypot(to_users[..., 0], to_users[..., 1]), self.chan)  # (A, K)
        to_eve = self.pos - self.eve_pos
        gain_ae = channel.a2a_gain(np.hypot(to_eve[:, 0], to_eve[:, 1]), self.chan)  # (A,)
        p_j = power[m] if self.has_jammer else 0.0
        g_ju = gain_au[m] if self.has_jammer else np.zeros(self.num_users)
        g_je = gain_ae[m] if self.has_jammer else 0.0
        r_user = channel.user_rates(power[:m], gain_au[:m], p_j, g_ju, self.chan)
        r_eve = channel.eavesdropper_rates(power[:m], gain_ae[:m], p_j, g_je, self.chan)
        sec = channel.secrecy_rates(r_user, r_eve)[self.cluster_of, np.arange(self.num_users)]  # (K,)
        # --- fairness and scheduling (eqn:4.17 - eqn:4.21)
        self.latch = fairness.update_latch(self.latch, self.jain, s.k_f)
        factor = fairness.fairness_factor(self.rcum, self.latch[self.cluster_of], s.r_max, s.k_gp)
        sched = fairness.schedule(factor * sec if self.fair else sec, self.cluster_of, m, acting[:m])
        fst = fairness.fair_secrecy_throughput(factor, sec, sched, s.slot_s)
        st = fairness.total_secrecy_throughput(sec, sched, s.slot_s)
        served = sched[sched >= 0]
        user_sched = np.zeros(self.num_users, dtype=bool)
        user_sched[served] = True
        self.rcum[served] += sec[served] * s.slot_s
        self.jain = fairness.jain_index(self.rcum, self.cluster_of, m)
        # --- rewards (eqn:4.27 - eqn:4.35)
        dist_prev = self.dist_end
        self.dist_end = np.linalg.norm(self.pos - self.end, axis=1)
        returning = self.energy <= return_energy_threshold(self.prop, self.dist_end, s.e_0)
        finished = acting & ((self.energy <= 0.0) | (self.slot >= s.max_slots))
        arrived = self.dist_end <= s.arrival_radius
        nodes = np.vstack((self.pos, self.eve_pos))
        dist_v = separation_violations(nodes, np.append(acting, True), s.min_distance)[:-1]
        terms = reward_terms(self.k, prop_power, s.slot_s, returning, dist_prev - self.dist_end, self.dist_end,
                             finished, arrived, st if not self.fair else fst, accel_v, dist_v)
        reward = np.where(acting, terms.total(), 0.0)
        self.active = acting & ~finished
        rec = SlotRecord(
            slot=self.slot, pos=self.pos.copy(), eve_pos=self.eve_pos.copy(), speed=self.speed.copy(),
            heading=heading, power=power, energy=self.energy.copy(), accel_violation=accel_v,
            distance_violation=dist_v, acting=acting, scheduled=sched,
            scheduled_rate=np.where(sched >= 0, sec[np.maximum(sched, 0)], 0.0), jain=self.jain.copy(),
            latch=self.latch.copy(), user_secrecy=sec, user_factor=factor, user_rcum=self.rcum.copy(),
            user_scheduled=user_sched, fst=fst, secrecy_throughput=st, reward=reward, terms=terms,
            finished=finished, arrived=arrived)
        return self.observe(), rec
