"""Rotary-wing propulsion energy (eqn:4.14 - eqn:4.16) and the return threshold (eqn:4.29)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import minimize_scalar

from ..config import ScenarioConfig


@dataclass(frozen=True)
class PropulsionModel:
    """Zeng, Xu, Zhang (2019) rotary-wing power model with the config's constants."""

    p_blade: float
    p_induced: float
    u_tip: float
    v0: float
    d0: float
    rho: float
    solidity: float
    area: float

    @classmethod
    def from_config(cls, s: ScenarioConfig) -> "PropulsionModel":
        return cls(s.p_blade, s.p_induced, s.u_tip, s.v0_hover, s.d0_drag, s.rho_air, s.solidity, s.rotor_area)

    def power(self, v: np.ndarray | float) -> np.ndarray:
        """Propulsion power P(v) in W: blade profile + induced + parasite (eqn:4.14).

        The induced term P_I sqrt(sqrt(1 + x^2) - x), x = v^2 / (2 v_0^2), is evaluated as
        P_I / sqrt(sqrt(1 + x^2) + x): the same number without the cancellation at high speed.
        """
        v = np.asarray(v, dtype=float)
        x = v * v / (2.0 * self.v0 * self.v0)
        blade = self.p_blade * (1.0 + 3.0 * v * v / (self.u_tip * self.u_tip))
        induced = self.p_induced / np.sqrt(np.sqrt(1.0 + x * x) + x)
        parasite = 0.5 * self.d0 * self.rho * self.solidity * self.area * v * v * v
        return blade + induced + parasite

    @cached_property
    def v_min_power(self) -> float:
        """Speed of minimum power (maximum endurance)."""
        return float(minimize_scalar(self.power, bounds=(0.0, 60.0), method="bounded", options={"xatol": 1e-8}).x)

    @cached_property
    def v_mr(self) -> float:
        """v_mr = argmin_v P(v)/v, the maximum-range speed (eqn:4.29)."""
        res = minimize_scalar(lambda v: self.power(v) / v, bounds=(0.5, 60.0), method="bounded",
                              options={"xatol": 1e-8})
        return float(res.x)

    @cached_property
    def p_mr(self) -> float:
        """P(v_mr) in W."""
        return float(self.power(self.v_mr))


def energy_after_slot(energy_j: np.ndarray, power_w: np.ndarray, slot_s: float) -> np.ndarray:
    """E_i[n] = E_i[n-1] - P(v_i[n]) delta_t, one slot of eqn:4.15."""
    return energy_j - power_w * slot_s


def residual_energy(model: PropulsionModel, e_max: float, speeds: np.ndarray, slot_s: float) -> np.ndarray:
    """E_i[n] = E_max - sum_{j<=n} P(v_i[j]) delta_t, cumulated along axis 0 (eqn:4.15)."""
    return e_max - np.cumsum(model.power(speeds) * slot_s, axis=0)


def return_energy_threshold(model: PropulsionModel, dist_to_end: np.ndarray, e_0: float) -> np.ndarray:
    """Adaptive threshold E_min = P(v_mr) ||Q - q^F|| / v_mr + E_0 (eqn:4.29)."""
    return model.p_mr / model.v_mr * np.asarray(dist_to_end) + e_0
