"""Stateful EWB plant simulator: the full model (eq 12-13) stepped exactly under ZOH input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ewb_plant.discretize import ZohCache
from ewb_plant.friction import ConstantMu, FrictionProfile
from ewb_plant.params import EWBParams, check_pad_mu

__all__ = ['PlantSample', 'EWBSimulator']


@dataclasses.dataclass(frozen=True)
class PlantSample:
    """Plant outputs at the end of a step (SI units)."""

    t_s: float
    clamp_force_N: float
    motor_angle_rad: float
    motor_rate_rad_s: float
    motor_current_A: float
    pad_mu: float            #: pad friction used over the step just taken (ground truth)
    voltage_applied_V: float  #: voltage after the power stage's clipping
    step_energy_J: float     #: exact ``int u i dt`` over the step


class EWBSimulator:
    """Full 5th-order EWB plant with a time-varying pad friction and a clipping power stage.

    Parameters
    ----------
    params : EWBParams
        Physical constants (``supply_voltage_max_V`` is the clipping level).
    pad_mu : FrictionProfile or float
        Pad friction mu_p(t); evaluated at the middle of each step and held over it.
    screw_efficiency : float, optional
        The plant's eta_p (defaults to ``params.screw_efficiency``).
    """

    def __init__(self, params: EWBParams, pad_mu: FrictionProfile | float = 0.35,
                 screw_efficiency: float | None = None) -> None:
        self.params = params
        self._cache = ZohCache(params)
        self.pad_mu_profile = pad_mu if callable(pad_mu) else ConstantMu(float(pad_mu))
        self.screw_efficiency = (params.screw_efficiency if screw_efficiency is None
                                 else float(screw_efficiency))
        if not (math.isfinite(self.screw_efficiency) and 0.0 < self.screw_efficiency <= 1.0):
            raise ValueError(f'screw_efficiency={self.screw_efficiency!r}: must lie in (0, 1]')
        self._c_force = params.caliper_stiffness_N_m * params.tan_alpha
        self.reset()

    def reset(self, state: np.ndarray | None = None, t_s: float = 0.0) -> None:
        """Start again from ``state`` (default: at rest, brake released) at time ``t_s``."""
        x = np.zeros(5) if state is None else np.asarray(state, dtype=float).copy()
        if x.shape != (5,):
            raise ValueError(f'state must have length 5, got shape {x.shape}')
        self.state = x
        self.t_s = float(t_s)

    @property
    def clamp_force_N(self) -> float:
        return float(self._c_force * self.state[0])

    def sample(self, pad_mu: float = math.nan, voltage: float = 0.0,
               energy: float = 0.0) -> PlantSample:
        x = self.state
        return PlantSample(self.t_s, self.clamp_force_N, float(x[2]), float(x[3]), float(x[4]),
                           pad_mu, voltage, energy)

    def measurement(self) -> tuple[float, float]:
        """(motor angle rad, motor rate rad/s) as the encoder reports them."""
        x = self.state
        return float(x[2]), float(x[3])

    def clip_voltage(self, voltage_V: float) -> float:
        if not math.isfinite(voltage_V):
            raise ValueError(f'voltage={voltage_V!r}: must be finite')
        u_max = self.params.supply_voltage_max_V
        return min(max(float(voltage_V), -u_max), u_max)

    def step(self, voltage_V: float, dt_s: float) -> PlantSample:
        """Apply ``voltage_V`` (clipped to +-U_max) for ``dt_s`` seconds; return the new outputs."""
        u = self.clip_voltage(voltage_V)
        mu = check_pad_mu(self.params, self.pad_mu_profile(self.t_s + 0.5 * dt_s), 'pad_mu')
        d = self._cache.get(mu, self.screw_efficiency, dt_s)
        x = self.state
        current_integral = float(d.Aint[4] @ x + d.Bint[4, 0] * u)
        self.state = d.Ad @ x + d.Bd[:, 0] * u
        self.t_s += dt_s
        return self.sample(mu, u, u * current_integral)
