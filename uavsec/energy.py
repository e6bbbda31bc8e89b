"""Rotary-wing propulsion energy (eqn:4.14 - eqn:4.16) and the return threshold (eqn:4.29)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import minimize_scalar

from .config import ScenarioConfig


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

    @cached_property
    def _coeffs(self) -> tuple[np.ndarray, ...]:
        """0-d arrays (P_B, P_I, 3 P_B / U_tip^2, 1 / (2 v_0^2), d_0 rho s A / 2, 1): eqn:4.14 as a polynomial."""
        c = (self.p_blade, self.p_induced, 3.0 * self.p_blade / self.u_tip**2, 1.0 / (2.0 * self.v0**2),
             0.5 * self.d0 * self.rho * self.solidity * self.area, 1.0)
        return tuple(np.array(x) for x in c)  # numpy is faster with 0-d arrays than with Python floats

    def power(self, v: np.ndarray | float) -> np.ndarray:
        """Propulsion power P(v) in W: blade profile + induced + parasite (eqn:4.14)."""
        v = np.asarray(v, dtype=float)
        if v.ndim == 0:  # scalars: the in-place steps of power_of need an array
            return self.power_of(v.reshape(1))[0]
        return self.power_of(v)

    def power_of(self, v: np.ndarray) -> np.ndarray:
        """P(v) (eqn:4.14) of a float array ``v`` with ndim >= 1, the environment's hot path.

        Evaluated as P_B + v^2 (3 P_B / U^2 + d_0 rho s A v / 2) + P_I / sqrt(sqrt(1 + x^2) + x)
        with x = v^2 / (2 v_0^2): the induced term uses sqrt(1 + x^2) - x = 1 / (sqrt(1 + x^2) + x),
        which is the same number without the cancellation at high speed.
        """
        pb, pi, kb, kx, kp, one = self._coeffs
        v2 = v * v
        x = v2 * kx
        induced = np.hypot(one, x)
        induced += x
        np.sqrt(induced, out=induced)
        out = v * kp
        out += kb
        out *= v2
        out += pb
        out += pi / induced
        return out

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


def residual_energy(model: PropulsionModel, e_max: float, speeds: np.ndarray, slot_s: float) -> np.ndarray:
    """E_i[n] = E_max - sum_{j<=n} P(v_i[j]) delta_t, cumulated along axis 0 (eqn:4.15)."""
    return e_max - np.cumsum(model.power(speeds) * slot_s, axis=0)


def return_energy_threshold(model: PropulsionModel, dist_to_end: np.ndarray, e_0: float) -> np.ndarray:
    """Adaptive threshold E_min = P(v_mr) ||Q - q^F|| / v_mr + E_0 (eqn:4.29)."""
    return model.p_mr * np.asarray(dist_to_end) / model.v_mr + e_0
