"""The multi-UAV secure-communication environment, vectorised over UAVs and users.

Timeline (docs/model.md sec. 2): in slot n every agent observes o[n-1] and commands
(speed, heading, power); each UAV moves Q[n-1] -> Q[n]; communication in slot n
uses Q[n] and the powers of slot n. A UAV whose energy reaches <= 0 has
finished: it stays where it is, transmits nothing and earns no more reward.

:class:`SecureUavEnv` is the array-level core used by the learner and the
evaluators; :mod:`uavsec.env.pz_env` wraps it in PettingZoo's ``ParallelEnv`` API.

``step`` is the paper's slot, written as calls of the per-equation functions of
:mod:`uavsec.model.kinematics` (eqn:1 - eqn:3), :mod:`uavsec.model.energy` (eqn:4.14 - eqn:4.15,
eqn:4.29), :mod:`uavsec.model.channel` (eqn:4 - eqn:4.11), :mod:`uavsec.model.fairness`
(eqn:4.17 - eqn:4.21) and :mod:`uavsec.model.rewards` (eqn:4.27 - eqn:4.35), each over
all UAVs and users at once. ``tests/test_env.py`` checks whole episodes against
an independent scalar re-implementation (``reference_episode``) and against
golden episodes stored in ``tests/data/``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import channel, fairness, kinematics
from ..config import Config, agent_names
from ..model.energy import PropulsionModel, energy_after_slot, return_energy_threshold
from ..model.rewards import RewardTerms, reward_terms
from ..model.scenario import Scenario

NUM_SCALARS = 3  # distance to end, speed, energy: the dimension-expanded inputs (docs/model.md sec. 8)
ACT_DIM = 3      # speed, heading, power: the lambda of every agent (eqn:4.26)


@dataclass
class SlotRecord:
    """What happened in one slot: the numbers of the per-slot log (docs/model.md sec. 12)."""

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


@dataclass
class _Motion:
    """Kinematics and energy of one slot (eqn:1, eqn:2, eqn:4.14, eqn:4.15), every UAV."""

    pos: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    power: np.ndarray
    energy: np.ndarray
    prop_power: np.ndarray
    accel_violation: np.ndarray


@dataclass
class _Service:
    """Rates, fairness bookkeeping and schedule of one slot (eqn:4.9 - eqn:4.21)."""

    user_secrecy: np.ndarray
    user_factor: np.ndarray
    latch: np.ndarray
    scheduled: np.ndarray
    scheduled_rate: np.ndarray
    user_scheduled: np.ndarray
    rcum: np.ndarray
    jain: np.ndarray
    fst: float
    secrecy_throughput: float


class SecureUavEnv:
    """Array-level environment. Agents are D1..DM, then J (absent in Ben2).

    State arrays (``pos``, ``speed``, ``energy``, ``active``, ``rcum``,
    ``latch``, ``jain``, ``dist_end``, ``eve_pos``) are *replaced* by fresh
    arrays every slot and never written afterwards, so a :class:`SlotRecord`
    shares them without copies. To change the state by hand, assign new arrays;
    do not write into them.
    """

    def __init__(self, cfg: Config, scenario: Scenario):
        s = cfg.scenario
        self.cfg, self.scenario = cfg, scenario
        self.s, self.rewards = s, cfg.rewards
        self.num_d = scenario.num_uavs
        self.has_jammer = cfg.has_jammer
        self.fair = cfg.fair_scheduling
        self.agents = agent_names(self.num_d, self.has_jammer)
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
        # (A, C_max) user index of each agent's Rcum inputs, padded with K (a zero); J has none
        self.members = np.full((self.num_agents, self.max_cluster), self.num_users)
        for m in range(self.num_d):
            idx = np.flatnonzero(self.cluster_of == m)
            self.members[m, : idx.size] = idx
        self.pos_dim = 2 * self.num_agents + 2
        self.observe_latch = cfg.train.observe_latch
        self.obs_dim = self.pos_dim + self.max_cluster + int(self.observe_latch) + NUM_SCALARS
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
        """tanh outputs lambda in [-1, 1]^3 -> (speed, heading, power) (eqn:4.26, docs/model.md sec. 8), for
        ``lam`` of shape (A, 3) or (..., A, 3)."""
        lam = np.clip(lam, -1.0, 1.0)
        speed = (lam[..., 0] + 1.0) * self.s.v_max / 2.0
        heading = lam[..., 1] * np.pi
        power = (lam[..., 2] + 1.0) * self.p_max / 2.0
        return speed, heading, power

    def observe(self) -> np.ndarray:
        """o_m (eqn:4.24) and o_J (eqn:4.25), normalised and padded to one width (A, obs_dim).

        Columns: positions of D1..DM, J, E / area; Rcum of the own cluster / R_max
        (zero-padded to the largest cluster, zeros for J); with ``train.observe_latch`` the own
        cluster's latch I_m (eqn:4.17; 0 for J); distance to end / area; speed / v_max; energy / E_max
        (the three scalars last: the dimension expansion reads them there).
        """
        s = self.s
        shared = np.concatenate((np.ravel(self.pos), self.eve_pos)) / s.area_size
        rcum = np.append(self.rcum, 0.0).take(self.members) / s.r_max
        own = np.stack((self.dist_end / s.area_size, self.speed / s.v_max, self.energy / s.e_max), axis=1)
        parts = [np.broadcast_to(shared, (self.num_agents, shared.size)), rcum]
        if self.observe_latch:
            parts.append(np.append(self.latch, np.zeros(self.num_agents - self.num_d))[:, None].astype(float))
        return np.concatenate((*parts, own), axis=1)

    def step(self, speed_cmd: np.ndarray, heading: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, SlotRecord]:
        """Advance one slot with physical commands (A,) each; returns (o[n], record).

        Moves (:meth:`_move`: eqn:1, eqn:2, eqn:4.14, eqn:4.15), serves (:meth:`_serve`: eqn:4 - eqn:4.21),
        then judges the slot: return threshold (eqn:4.28, eqn:4.29), arrival (eqn:4.31), separation
        (eqn:3) and the reward r_i[n] (eqn:4.27 - eqn:4.35, :func:`uavsec.model.rewards.reward_terms`).
        """
        s = self.s
        n = self.slot = self.slot + 1
        acting = self.active
        motion = self._move(acting, speed_cmd, heading, power)
        eve = kinematics.eavesdropper_position(self.scenario.eve_start, self.scenario.eve_end, s.eve_speed,
                                               n * s.slot_s)
        service = self._serve(acting, motion.pos, motion.power, eve)
        dist = np.linalg.norm(motion.pos - self.end, axis=1)
        returning = motion.energy <= return_energy_threshold(self.prop, dist, s.e_0)      # xi_rd (eqn:4.28, eqn:4.29)
        finished = acting.copy() if n >= s.max_slots else acting & (motion.energy <= 0.0)  # Algorithm 1
        arrived = dist <= s.arrival_radius                                                 # xi_ar (eqn:4.31)
        nodes = np.vstack((motion.pos, eve))
        close = kinematics.separation_violations(nodes, np.append(acting, True), s.min_distance)[:-1]  # eqn:3
        throughput = service.fst if self.fair else service.secrecy_throughput
        terms = reward_terms(self.rewards, motion.prop_power, s.slot_s, returning, self.dist_end - dist, dist, finished,
                             arrived, throughput, motion.accel_violation, close)
        reward = np.where(acting, terms.total(), 0.0)                                      # eqn:4.35
        self.pos, self.speed, self.energy, self.eve_pos = motion.pos, motion.speed, motion.energy, eve
        self.rcum, self.latch, self.jain, self.dist_end = service.rcum, service.latch, service.jain, dist
        self.active = acting & ~finished
        rec = SlotRecord(
            slot=n, pos=motion.pos, eve_pos=eve, speed=motion.speed, heading=motion.heading, power=motion.power,
            energy=motion.energy, accel_violation=motion.accel_violation, distance_violation=close, acting=acting,
            scheduled=service.scheduled, scheduled_rate=service.scheduled_rate, jain=service.jain,
            latch=service.latch, user_secrecy=service.user_secrecy, user_factor=service.user_factor,
            user_rcum=service.rcum, user_scheduled=service.user_scheduled, fst=service.fst,
            secrecy_throughput=service.secrecy_throughput, reward=reward, terms=terms, finished=finished,
            arrived=arrived)
        return self.observe(), rec

    # ------------------------------------------------------------ the parts of a slot
    def _move(self, acting: np.ndarray, speed_cmd: np.ndarray, heading: np.ndarray, power: np.ndarray) -> _Motion:
        """Kinematics (eqn:1, eqn:2, C5-C7) and energy (eqn:4.14, eqn:4.15); finished UAVs stay and hold."""
        s = self.s
        pos, speed, accel_v = kinematics.kinematic_step(self.pos, self.speed, np.asarray(speed_cmd, float),
                                                        np.asarray(heading, float), s.slot_s, s.a_min, s.a_max,
                                                        s.v_max)
        pos = np.where(acting[:, None], pos, self.pos)
        speed = np.where(acting, speed, 0.0)
        prop_power = self.prop.power(speed)
        energy = np.where(acting, energy_after_slot(self.energy, prop_power, s.slot_s), self.energy)
        return _Motion(pos=pos, speed=speed, heading=np.where(acting, heading, 0.0),
                       power=np.where(acting, np.clip(power, 0.0, self.p_max), 0.0), energy=energy,
                       prop_power=prop_power, accel_violation=accel_v & acting)

    def _secrecy(self, pos: np.ndarray, power: np.ndarray, eve: np.ndarray) -> np.ndarray:
        """R^sec of every user from its cluster's D: gains (eqn:4, eqn:4.5, eqn:4.6, eqn:4.61, A2A), rates
        (eqn:4.9, eqn:4.10) and secrecy rates (eqn:4.11); J's power only interferes."""
        m, p = self.num_d, self.chan
        gain_u = channel.a2g_gain(kinematics.horizontal_distances(pos, self.users), p)     # (A, K) eqn:4.6, eqn:4.61
        gain_e = channel.a2a_gain(kinematics.horizontal_distances(pos, eve[None])[:, 0], p)  # (A,)
        p_j, g_ju, g_je = (power[m], gain_u[m], gain_e[m]) if self.has_jammer else (0.0, np.zeros(self.num_users), 0.0)
        rate_u = channel.user_rates(power[:m], gain_u[:m], p_j, g_ju, p)                    # eqn:4.9
        rate_e = channel.eavesdropper_rates(power[:m], gain_e[:m], p_j, g_je, p)            # eqn:4.10
        return channel.serving_secrecy_rates(channel.secrecy_rates(rate_u, rate_e), self.cluster_of)  # eqn:4.11

    def _serve(self, acting: np.ndarray, pos: np.ndarray, power: np.ndarray, eve: np.ndarray) -> _Service:
        """Fairness and scheduling of the slot on the rates of eqn:4.11: latch and Jain index (eqn:4.17),
        factor (eqn:4.18), schedule (eqn:4.19), FST (eqn:4.20), cumulative throughput (eqn:4.21)."""
        m, s, dt = self.num_d, self.s, self.s.slot_s
        sec = self._secrecy(pos, power, eve)
        latch = fairness.update_latch(self.latch, self.jain, s.k_f)                         # eqn:4.17
        factor = fairness.fairness_factor(self.rcum, latch[self.cluster_of], s.r_max, s.k_gp)  # eqn:4.18
        score = factor * sec if self.fair else sec                                          # Ben1: max rate
        scheduled = fairness.schedule(score, self.cluster_of, m, acting[:m])                # eqn:4.19
        rcum = fairness.accumulate_throughput(self.rcum, scheduled, sec, dt)
        return _Service(
            user_secrecy=sec, user_factor=factor, latch=latch, scheduled=scheduled,
            scheduled_rate=np.where(scheduled >= 0, sec[np.maximum(scheduled, 0)], 0.0),
            user_scheduled=fairness.scheduled_mask(scheduled, self.num_users), rcum=rcum,
            jain=fairness.jain_index(rcum, self.cluster_of, m),                            # f_m[n], after slot n
            fst=fairness.fair_secrecy_throughput(factor, sec, scheduled, dt),                # eqn:4.20
            secrecy_throughput=fairness.total_secrecy_throughput(sec, scheduled, dt))       # totalsecthroughput
