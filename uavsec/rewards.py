"""Per-UAV rewards r = r_ec + r_rd + r_ar + r_sec + r_A + r_L (eqn:4.27 - eqn:4.35)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import RewardConfig


@dataclass
class RewardTerms:
    """The six reward terms of every controlled UAV in one slot, each shape (A,)."""

    energy: np.ndarray
    return_dist: np.ndarray
    arrival: np.ndarray
    secrecy: np.ndarray
    accel: np.ndarray
    distance: np.ndarray

    def total(self) -> np.ndarray:
        """r_i[n] (eqn:4.35)."""
        return self.energy + self.return_dist + self.arrival + self.secrecy + self.accel + self.distance


class RewardKernel:
    """:func:`reward_terms` with its constants prepared once, for the per-slot hot path.

    Constants become 0-d arrays or lookup tables indexed by the boolean
    indicators (numpy is faster with those than with Python floats). Build a
    new kernel if the :class:`RewardConfig` changes.
    """

    def __init__(self, k: RewardConfig, slot_s: float):
        self.k, self.slot_s = k, slot_s
        self._ec = np.array(-k.kappa_ec * slot_s)
        self._rd1, self._rd2, self._rd3 = np.array(k.kappa_rd1), np.array(k.kappa_rd2), np.array(k.kappa_rd3)
        self._one = np.array(1.0)
        self._arrival = np.array([k.kappa_nar, k.kappa_ar])   # indexed by xi_ar
        self._accel = np.array([0.0, k.kappa_a])              # indexed by xi_A
        self._distance = np.array([0.0, k.kappa_l])           # indexed by xi_L
        self._ones_cache = np.ones(0)

    def terms(self, power_w: np.ndarray, returning: np.ndarray, delta_dist: np.ndarray, dist_to_end: np.ndarray,
              last_slot: np.ndarray, arrived: np.ndarray, throughput_mbit: float, accel_violation: np.ndarray,
              distance_violation: np.ndarray) -> RewardTerms:
        """The six terms (see :func:`reward_terms`); boolean inputs must be bool arrays of shape (A,)."""
        return self.terms_and_total(power_w, returning, delta_dist, dist_to_end, last_slot, arrived,
                                    throughput_mbit, accel_violation, distance_violation)[0]

    def terms_and_total(self, power_w: np.ndarray, returning: np.ndarray, delta_dist: np.ndarray,
                        dist_to_end: np.ndarray, last_slot: np.ndarray, arrived: np.ndarray, throughput_mbit: float,
                        accel_violation: np.ndarray, distance_violation: np.ndarray) -> tuple[RewardTerms, np.ndarray]:
        """The terms and r_i[n] (eqn:4.35); the sum skips terms that are all zero (adding 0.0 is exact)."""
        k = self.k
        a = returning.shape[0]
        none = bytes(a)  # tobytes() of an all-False (A,) bool array: a cheap "none set" test
        energy = power_w * self._ec
        accel = self._accel.take(accel_violation)
        distance = self._distance.take(distance_violation)
        if returning.tobytes() == none:
            rd = np.zeros(a)
            secrecy = self._ones(a) * (k.kappa_th * throughput_mbit)
            total = energy + secrecy
        else:
            rd = (delta_dist * self._rd1 + self._rd2 / (dist_to_end * self._rd3 + self._one)) * returning
            secrecy = np.array((k.kappa_th * throughput_mbit, k.kappa_nth * throughput_mbit)).take(returning)
            total = energy + rd
            total += secrecy
        if last_slot.tobytes() == none:
            arrival = np.zeros(a)
        else:  # the order of eqn:4.35's sum: energy, return, arrival, secrecy, ...
            arrival = np.where(last_slot, self._arrival.take(arrived), 0.0)
            total = energy + rd
            total += arrival
            total += secrecy
        total += accel
        total += distance
        return RewardTerms(energy, rd, arrival, secrecy, accel, distance), total  # positional: field order

    def _ones(self, a: int) -> np.ndarray:
        if self._ones_cache.shape[0] != a:
            self._ones_cache = np.ones(a)
        return self._ones_cache


def reward_terms(k: RewardConfig, power_w: np.ndarray, slot_s: float, returning: np.ndarray,
                 delta_dist: np.ndarray, dist_to_end: np.ndarray, last_slot: np.ndarray, arrived: np.ndarray,
                 throughput_mbit: float, accel_violation: np.ndarray, distance_violation: np.ndarray) -> RewardTerms:
    """All reward terms of one slot.

    - r_ec = -kappa_ec P_i delta_t (eqn:4.27)
    - r_rd = (kappa_rd1 Delta d + kappa_rd2 / (1 + kappa_rd3 d)) xi_rd (eqn:4.30), xi_rd of eqn:4.28
    - r_ar = kappa_ar or kappa_nar at the UAV's last slot (eqn:4.31)
    - r_sec = (kappa_th (1 - xi_rd) + kappa_nth xi_rd) R^ins (eqn:4.32); Ben1 passes its total ST
    - r_A = kappa_A xi_A, r_L = kappa_L xi_L (conAcce, conDis)
    """
    floats = [np.asarray(x, dtype=float) for x in (power_w, delta_dist, dist_to_end)]
    bools = [np.asarray(x, dtype=bool) for x in (returning, last_slot, arrived, accel_violation, distance_violation)]
    # accept scalars and broadcastable shapes, as plain numpy arithmetic would
    p, dd, d, ret, last, arr, acc, dis = (np.ascontiguousarray(x).reshape(-1)
                                          for x in np.broadcast_arrays(*floats, *bools))
    return RewardKernel(k, slot_s).terms(p, ret, dd, d, last, arr, float(throughput_mbit), acc, dis)
