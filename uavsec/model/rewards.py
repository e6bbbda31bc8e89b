"""Per-UAV rewards r = r_ec + r_rd + r_ar + r_sec + r_A + r_L (eqn:4.27 - eqn:4.35)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import RewardConfig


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


def reward_terms(rewards: RewardConfig, power_w: np.ndarray, slot_s: float, returning: np.ndarray,
                 delta_dist: np.ndarray, dist_to_end: np.ndarray, last_slot: np.ndarray, arrived: np.ndarray,
                 throughput_mbit: float, accel_violation: np.ndarray, distance_violation: np.ndarray) -> RewardTerms:
    """All reward terms of one slot.

    - r_ec = -kappa_ec P_i delta_t (eqn:4.27)
    - r_rd = (kappa_rd1 Delta d + kappa_rd2 / (1 + kappa_rd3 d)) xi_rd (eqn:4.30), xi_rd of eqn:4.28
    - r_ar = kappa_ar or kappa_nar at the UAV's last slot (eqn:4.31)
    - r_sec = (kappa_th (1 - xi_rd) + kappa_nth xi_rd) R^ins (eqn:4.32); Ben1 passes its total ST
    - r_A = kappa_A xi_A, r_L = kappa_L xi_L (conAcce, conDis)

    Inputs are arrays over the UAVs (A,), or scalars; the terms broadcast like numpy arithmetic.
    """
    p, dd, d = (np.asarray(x, dtype=float) for x in (power_w, delta_dist, dist_to_end))
    ret, last, arr, acc, dis = (np.asarray(x, dtype=bool) for x in (returning, last_slot, arrived, accel_violation,
                                                                     distance_violation))
    energy = -rewards.kappa_ec * p * slot_s                                                    # eqn:4.27
    near = rewards.kappa_rd2 / (1.0 + rewards.kappa_rd3 * d)
    return_dist = np.where(ret, rewards.kappa_rd1 * dd + near, 0.0)                              # eqn:4.30
    arrival = np.where(last, np.where(arr, rewards.kappa_ar, rewards.kappa_nar), 0.0)            # eqn:4.31
    secrecy = np.where(ret, rewards.kappa_nth, rewards.kappa_th) * float(throughput_mbit)        # eqn:4.32
    accel = np.where(acc, rewards.kappa_a, 0.0)                                                  # conAcce
    distance = np.where(dis, rewards.kappa_l, 0.0)                                               # conDis
    return RewardTerms(energy, return_dist, arrival, secrecy, accel, distance)
