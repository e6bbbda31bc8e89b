"""The multi-UAV secure-communication environment, vectorised over UAVs and users.

Timeline (model.md sec. 2): in slot n every agent observes o[n-1] and commands
(speed, heading, power); each UAV moves Q[n-1] -> Q[n]; communication in slot n
uses Q[n] and the powers of slot n. A UAV whose energy reaches <= 0 has
finished: it stays where it is, transmits nothing and earns no more reward.

:class:`SecureUavEnv` is the array-level core used by the learner and the
evaluators; :mod:`uavsec.pz_env` wraps it in PettingZoo's ``ParallelEnv`` API.

Speed: a slot of the default scenario is ~120 numpy calls on arrays of 3-40
numbers, so the per-call overhead is the cost, not the arithmetic. ``step``
therefore fuses what it can (one distance table for A2G, A2A and separation;
dB constants folded into linear factors, :class:`uavsec.channel.FusedGains`),
uses 0-d / row arrays instead of Python floats, writes the new state into one
fresh vector that the observation is gathered from, and skips masks while
every UAV flies. The readable per-equation functions (``channel.user_rates``,
``fairness.schedule``, ...) stay the reference; ``tests/test_env.py`` checks
whole episodes against an independent scalar re-implementation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import channel
from .config import Config
from .energy import PropulsionModel
from .rewards import RewardKernel, RewardTerms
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
        self._precompute(sizes)
        self.reset()

    # ------------------------------------------------------------ set-up
    def _precompute(self, sizes: np.ndarray) -> None:
        """Index tables and constants of the fused per-slot computation, built once.

        Constants are 0-d or (A,) arrays: numpy is faster with them than with Python floats.
        """
        a, m, k, s = self.num_agents, self.num_d, self.num_users, self.s
        c = self._c = _Constants()
        c.dt = s.slot_s
        c.dt_is_one = s.slot_s == 1.0
        c.max_slots = s.max_slots
        c.dt0, c.half_dt2 = np.array(s.slot_s), np.array(0.5 * s.slot_s * s.slot_s)
        c.zero, c.j = np.array(0.0), np.array(1j)
        c.zero_a, c.v_max = np.zeros(a), np.full(a, s.v_max)
        c.a_min, c.a_max = np.full(a, s.a_min), np.full(a, s.a_max)
        c.noise, c.rate_scale = np.array(self.chan.noise_w), np.array(self.chan.rate_scale)
        c.k_f, c.r_max, c.half_kgp = np.array(s.k_f), np.array(s.r_max), np.array(0.5 * s.k_gp)
        c.e_0, c.p_per_v = np.array(s.e_0), np.array(self.prop.p_mr / self.prop.v_mr)  # eqn:4.29
        c.radius, c.tiny = np.array(s.arrival_radius), np.array(5e-324)  # tiny: the smallest double > 0
        c.ones_a, c.ones_m = np.ones(a), np.ones(m)
        c.lam_lo, c.lam_hi = np.full((a, 3), -1.0), np.full((a, 3), 1.0)
        c.lam_shift, c.lam_div = np.tile([1.0, 0.0, 1.0], (a, 1)), np.tile([2.0, 1.0, 2.0], (a, 1))
        c.lam_scale = np.stack([np.full(a, s.v_max), np.full(a, np.pi), self.p_max], axis=1)
        c.all_true, c.no_latch = np.ones(a, bool).tobytes(), np.zeros(m, bool).tobytes()
        self._sizes = sizes.astype(float)
        self._clusters_full = bool((sizes > 0).all())
        self._rewards = RewardKernel(self.k, s.slot_s)
        # receivers of the fused distance table (A, T), positions as complex x + iy:
        # users 0..K-1, E at K, the UAVs themselves at K+1..K+A (for the separation check)
        t = k + 1 + a
        self._tz = np.zeros(t, dtype=complex)
        self._tz[:k] = self.users[:, 0] + 1j * self.users[:, 1]
        self._gains = channel.FusedGains(self.chan, np.arange(t) == k)
        self._end_z = self.end[:, 0] + 1j * self.end[:, 1]
        # flat indices into the received-power table: D_{c(k)} at U_k, then D_m at E ...
        self._sig_idx = np.concatenate((self.cluster_of * t + np.arange(k), np.arange(m) * t + k))
        # ... the total received power at the same receiver, and R_{c(k),E} in the rate vector
        self._tot_idx = np.concatenate((np.arange(k), np.full(m, k)))
        self._eve_rate_of_user = k + self.cluster_of
        # separation check on columns K.. of the distance table: d^2 < D^2, and limit 0 for a UAV's own column
        self._sep_limit = np.full((a, 1 + a), s.min_distance * s.min_distance)
        self._sep_limit[np.arange(a), 1 + np.arange(a)] = 0.0
        self._members_flat = self.members.ravel()
        self._row_off = np.arange(m) * self.max_cluster
        # (K + 1, M) membership matrix: per-cluster sums of Rcum and Rcum^2 in one matmul (eqn:4.17)
        self._member_mat = np.zeros((k + 1, m))
        self._member_mat[np.arange(k), self.cluster_of] = 1.0
        start, end = np.asarray(self.scenario.eve_start, float), np.asarray(self.scenario.eve_end, float)
        delta = end - start
        self._eve_line = (float(start[0]), float(start[1]), float(delta[0]), float(delta[1]),
                          float(np.hypot(*delta)), float(s.eve_speed), float(s.slot_s))
        self._eve_table = [self._eve_at(n) for n in range(s.max_slots + 1)]  # E's path is fixed: look it up
        self._build_layout()

    def _build_layout(self) -> None:
        """Layout of the per-slot state vector and the gather that turns it into o[n].

        State vector: [Q of D1..DM, J as x0 y0 x1 y1 ... | E x y | Rcum (K) 0 | Rcum^2 (K) 0 |
        distance to end (A) | speed (A) | energy (A)]. Each slot writes a fresh one;
        pos, rcum, speed, ... are views into it.
        """
        a, m, k, s = self.num_agents, self.num_d, self.num_users, self.s
        self._o_r = 2 * a + 2
        self._o_q = self._o_r + k + 1
        self._o_d = self._o_q + k + 1
        self._o_s = self._o_d + a
        self._o_e = self._o_s + a
        self._state_len = self._o_e + a
        idx = np.empty((a, self.obs_dim), dtype=np.intp)
        scale = np.empty((a, self.obs_dim))
        p = self.pos_dim
        idx[:, :p] = np.arange(p)
        scale[:, :p] = s.area_size
        idx[:, p: p + self.max_cluster] = self._o_r + k  # the trailing 0 of the Rcum block: J, padding
        idx[:m, p: p + self.max_cluster] = self._o_r + self.members
        scale[:, p: p + self.max_cluster] = s.r_max
        idx[:, -3], idx[:, -2], idx[:, -1] = self._o_d + np.arange(a), self._o_s + np.arange(a), self._o_e + np.arange(a)
        scale[:, -3], scale[:, -2], scale[:, -1] = s.area_size, s.v_max, s.e_max
        self._obs_idx, self._obs_scale = idx, scale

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
        self._pos_ref, self._z = self.pos, self.pos.reshape(-1).view(complex)
        return self.observe()

    @property
    def episode_over(self) -> bool:
        return not self.active.any()

    def commands_from_actions(self, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tanh outputs lambda in [-1, 1]^3 -> (speed, heading, power) (model.md sec. 8)."""
        c = self._c
        cmd = np.minimum(np.maximum(lam, c.lam_lo), c.lam_hi)
        cmd += c.lam_shift   # all three columns in one go: (lambda + shift) * scale / div, the order of
        cmd *= c.lam_scale   # (lambda_v + 1) v_max / 2, lambda_phi pi (shift 0, div 1), (lambda_p + 1) P_max / 2
        cmd /= c.lam_div
        return cmd[:, 0], cmd[:, 1], cmd[:, 2]

    def observe(self) -> np.ndarray:
        """o_m (eqn:4.24) and o_J (eqn:4.25), normalised and padded to one width (A, obs_dim).

        Columns: positions of D1..DM, J, E / area; Rcum of the own cluster / R_max
        (zero-padded to the largest cluster, zeros for J); distance to end / area;
        speed / v_max; energy / E_max.
        """
        state = np.concatenate((np.ravel(self.pos), self.eve_pos, self.rcum, (0.0,), self.rcum * self.rcum, (0.0,),
                                self.dist_end, self.speed, self.energy)).astype(float)
        obs = state.take(self._obs_idx)
        obs /= self._obs_scale
        return obs

    def _eve_at(self, slot: int) -> tuple[float, float, complex]:
        """Q_E[n] (model.md sec. 2) as (x, y, x + iy), scalar arithmetic in the order of
        kinematics.eavesdropper_position."""
        sx, sy, dx, dy, length, v_e, dt = self._eve_line
        if length == 0.0:
            return sx, sy, complex(sx, sy)
        travelled = min(v_e * (slot * dt), length)
        x, y = sx + travelled * dx / length, sy + travelled * dy / length
        return x, y, complex(x, y)

    def step(self, speed_cmd: np.ndarray, heading: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, SlotRecord]:
        """Advance one slot with physical commands (A,) each; returns (o[n], record).

        One fused pass: the horizontal distances of every UAV to every user, to
        E and to every UAV form one (A, K + 1 + A) table, from which the A2G gains
        (eqn:4 - eqn:4.61), the A2A gains, the user and E rates (eqn:4.9,
        eqn:4.10) and the separation check (eqn:3) all come.
        """
        c, m, k, a = self._c, self.num_d, self.num_users, self.num_agents
        n = self.slot + 1
        self.slot = n
        acting = self.active
        full = acting.tobytes() == c.all_true  # every UAV flying: no masks needed
        state = np.zeros(self._state_len)
        # --- kinematics (eqn:1, eqn:2, C5-C7; model.md sec. 3), positions as x + iy
        speed0 = self.speed
        v_cmd = np.minimum(np.maximum(speed_cmd, c.zero_a), c.v_max)
        wanted = v_cmd - speed0
        if not c.dt_is_one:
            wanted /= c.dt0
        accel = np.minimum(np.maximum(wanted, c.a_min), c.a_max)
        accel_v = accel != wanted  # clipped <=> outside [a_min, a_max]
        travel = accel * c.half_dt2
        travel += speed0 if c.dt_is_one else speed0 * c.dt0
        z_old = self._z if self.pos is self._pos_ref else np.ascontiguousarray(self.pos, float).reshape(-1).view(complex)
        z = state[: 2 * a].view(complex)
        step_z = np.exp(np.multiply(heading, c.j))  # (cos phi, sin phi)
        step_z *= travel
        np.add(z_old, step_z, out=z)
        speed = state[self._o_s: self._o_e]
        if c.dt_is_one:  # v + a >= 0 exactly here (a >= v_cmd - v >= -v), so only the v_max clip is needed
            np.add(accel, speed0, out=speed)
        else:
            np.multiply(accel, c.dt0, out=speed)
            speed += speed0
            np.maximum(speed, c.zero_a, out=speed)
        np.minimum(speed, c.v_max, out=speed)
        power = np.minimum(np.maximum(power, c.zero_a), self.p_max)
        if full:
            heading = np.array(heading, dtype=float)  # own copy for the record
        else:
            inactive = ~acting
            np.copyto(z, z_old, where=inactive)
            np.copyto(speed, c.zero, where=inactive)
            accel_v &= acting
            np.copyto(power, c.zero, where=inactive)
            heading = np.where(acting, heading, 0.0)
        # --- energy (eqn:4.14, eqn:4.15)
        prop_power = self.prop.power_of(speed)
        energy = state[self._o_e:]
        np.subtract(self.energy, prop_power if c.dt_is_one else prop_power * c.dt0, out=energy)
        if not full:
            np.copyto(energy, self.energy, where=inactive)
        ex, ey, ez = self._eve_table[n] if n < len(self._eve_table) else self._eve_at(n)
        state[2 * a], state[2 * a + 1] = ex, ey
        # --- channel (eqn:4 - eqn:4.11) on the fused distance table
        tz = self._tz
        tz[k] = ez
        tz[k + 1:] = z
        received, hh = self._gains(np.abs(np.subtract.outer(z, tz)))  # gains, horizontal^2 (A, T)
        received *= power[:, None]                                     # received power, W
        total = np.dot(c.ones_a, received)
        sig = received.take(self._sig_idx)                             # D_{c(k)} at U_k, then D_m at E
        interference = total.take(self._tot_idx)
        interference -= sig
        interference += c.noise
        np.divide(sig, interference, out=sig)
        np.log1p(sig, out=sig)                                         # rates / (B / ln 2)
        sec_pad = np.empty(k + 1)
        sec_pad[k] = 0.0
        sec = sec_pad[:k]
        np.subtract(sig[:k], sig.take(self._eve_rate_of_user), out=sec)
        np.maximum(sec, c.zero, out=sec)                               # eqn:4.11, from the cluster's UAV
        sec *= c.rate_scale
        # --- fairness and scheduling (eqn:4.17 - eqn:4.21)
        latch = self.latch | (self.jain >= c.k_f)
        f_pad = np.empty(k + 1)
        f_pad[k] = 0.0
        factor = f_pad[:k]
        np.subtract(c.r_max, self.rcum, out=factor)  # eqn:4.18 as tanh((R_max - Rcum) k_gp / 2)
        factor *= c.half_kgp
        np.tanh(factor, out=factor)
        if latch.tobytes() != c.no_latch:
            np.copyto(factor, 1.0, where=latch.take(self.cluster_of))
        score = f_pad * sec_pad if self.fair else sec_pad.copy()       # Ben1: max secrecy rate
        score[k] = -np.inf                                             # the padding of `members` never wins
        chosen = self._members_flat.take(score.take(self.members).argmax(axis=1) + self._row_off)
        if full and self._clusters_full:
            sched = chosen
        else:  # finished UAVs (and empty clusters) schedule nobody: index K is the zero padding
            chosen = np.where(acting[:m] & (chosen < k), chosen, k)
            sched = np.where(chosen < k, chosen, -1)
        sched_rate = sec_pad.take(chosen)
        fst = float(np.dot(f_pad.take(chosen), sched_rate)) * c.dt
        st = float(np.dot(c.ones_m, sched_rate)) * c.dt
        user_sched = np.zeros(k + 1, dtype=bool)
        user_sched[chosen] = True
        rcum_pad = state[self._o_r: self._o_q]
        rcum_pad[chosen] = sched_rate if c.dt_is_one else sched_rate * c.dt0
        rcum = rcum_pad[:k]
        rcum += self.rcum
        np.multiply(rcum_pad, rcum_pad, out=state[self._o_q: self._o_d])
        sums = np.dot(state[self._o_r: self._o_d].reshape(2, k + 1), self._member_mat)  # per cluster: x, x^2
        jain = sums[0]
        jain *= jain
        denom = sums[1] * self._sizes
        np.maximum(denom, c.tiny, out=denom)                           # 0 / 5e-324 = 0: f_m = 0 while all x = 0
        jain /= denom                                                  # f_m[n] (eqn:4.17's f^)
        # --- rewards (eqn:4.27 - eqn:4.35)
        dist = state[self._o_d: self._o_s]
        np.abs(np.subtract(z, self._end_z), out=dist)
        threshold = dist * c.p_per_v                                   # E_min (eqn:4.29)
        threshold += c.e_0
        returning = energy <= threshold
        if n >= c.max_slots:
            finished = acting.copy()
        else:
            finished = energy <= c.zero
            if not full:
                finished &= acting
        arrived = dist <= c.radius
        close = np.less(hh[:, k:], self._sep_limit)                    # to E and to the other UAVs (eqn:3)
        if not full:
            close &= acting[:, None]
            close[:, 1:] &= acting
        dist_v = np.logical_or.reduce(close, axis=1)
        terms, reward = self._rewards.terms_and_total(prop_power, returning, self.dist_end - dist, dist, finished,
                                                      arrived, fst if self.fair else st, accel_v, dist_v)
        if full:
            self.active = ~finished
        else:
            reward = np.where(acting, reward, 0.0)
            self.active = acting & ~finished
        pos = state[: 2 * a].reshape(a, 2)
        eve_pos = state[2 * a: 2 * a + 2]
        self.pos, self.speed, self.energy, self.eve_pos = pos, speed, energy, eve_pos
        self.rcum, self.latch, self.jain, self.dist_end = rcum, latch, jain, dist
        self._pos_ref, self._z = pos, z
        obs = state.take(self._obs_idx)
        obs /= self._obs_scale
        # positional in field order (faster than keywords; tests/test_env.py checks the order)
        rec = SlotRecord(n, pos, eve_pos, speed, heading, power, energy, accel_v, dist_v, acting, sched, sched_rate,
                         jain, latch, sec, factor, rcum, user_sched[:k], fst, st, reward, terms, finished, arrived)
        return obs, rec


class _Constants:
    """Per-environment constants of the hot path (plain attributes)."""
