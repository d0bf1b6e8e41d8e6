"""Stateful EWB plant simulator: the full model (eq 12-13) stepped exactly under ZOH input,
with the actuator effects of the parameter file (:mod:`ewb_plant.actuator`) when any is on."""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict

import numpy as np

from ewb_plant.actuator import (ActuatorBank, EffectArrays, PeriodMatrices, caliper_force,
                                needs_substeps, stack_steps, substep_discretization)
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
        Physical constants (``supply_voltage_max_V`` is the clipping level) and the actuator
        effects (all off by default: the paper's plant, bit for bit).
    pad_mu : FrictionProfile or float
        Pad friction mu_p(t); evaluated at the middle of each step and held over it.
    screw_efficiency : float, optional
        The plant's eta_p (defaults to ``params.screw_efficiency``).

    Notes
    -----
    The API a caller (the offline runner, the plant node) uses:

    * :meth:`step` ``(voltage_V, dt_s)`` applies the command through the power stage (clip at
      +-U_max, or the supply bus and the current limit when modelled) and integrates the plant;
    * :meth:`measurement` is what the encoder reports now: the exact (angle, rate) of the ideal
      encoder, else the quantised, differenced, filtered, noisy and delayed reading;
    * :attr:`supply_voltage_V` is the measured supply (bus) voltage, V: what the law saturates
      at (``Measurement.supply_voltage_V``); ``supply_voltage_max_V`` without a supply model
      (:attr:`has_supply_model` False), so it is always a finite number to publish;
    * :attr:`clamp_force_N` and :attr:`state` are ground truth.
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
        #: The effect keys that are on; none: the paper's plant (nothing below runs).
        self.effects = params.effects_on
        self._bank = ActuatorBank(EffectArrays.from_params([params])) if self.effects else None
        self._substeps = needs_substeps(params)
        self._sub_cache: OrderedDict[tuple[float, float, float], PeriodMatrices] = OrderedDict()
        self.reset()

    def reset(self, state: np.ndarray | None = None, t_s: float = 0.0) -> None:
        """Start again from ``state`` (default: at rest, brake released) at time ``t_s``."""
        x = np.zeros(5) if state is None else np.asarray(state, dtype=float).copy()
        if x.shape != (5,):
            raise ValueError(f'state must have length 5, got shape {x.shape}')
        self.state = x
        self.t_s = float(t_s)
        if self._bank is not None:
            self._bank.reset(x[:, None])

    @property
    def has_supply_model(self) -> bool:
        """True if the supply is modelled (``supply_emf_V`` or ``supply_emf_profile`` set)."""
        return self._bank is not None and bool(self._bank.fx.supply_on[0])

    @property
    def supply_voltage_V(self) -> float:
        """Measured supply (bus) voltage now, V; ``supply_voltage_max_V`` without a model."""
        if self._bank is None:
            return self.params.supply_voltage_max_V
        return float(self._bank.bus_V[0])

    @property
    def clamp_force_N(self) -> float:
        if self._bank is not None and self._bank.fx.nonlinear_force:
            return float(caliper_force(self.state[0:1], self._bank.fx)[0])
        return float(self._c_force * self.state[0])

    def sample(self, pad_mu: float = math.nan, voltage: float = 0.0,
               energy: float = 0.0) -> PlantSample:
        x = self.state
        return PlantSample(self.t_s, self.clamp_force_N, float(x[2]), float(x[3]), float(x[4]),
                           pad_mu, voltage, energy)

    def measurement(self) -> tuple[float, float]:
        """(motor angle rad, motor rate rad/s) as the encoder reports them (exact for the ideal
        encoder; quantised, differenced, filtered, noisy, delayed as the effects say)."""
        if self._bank is not None:
            theta, omega = self._bank.reading
            return float(theta[0]), float(omega[0])
        x = self.state
        return float(x[2]), float(x[3])

    def clip_voltage(self, voltage_V: float) -> float:
        if not math.isfinite(voltage_V):
            raise ValueError(f'voltage={voltage_V!r}: must be finite')
        u_max = self.params.supply_voltage_max_V
        return min(max(float(voltage_V), -u_max), u_max)

    def step(self, voltage_V: float, dt_s: float) -> PlantSample:
        """Apply ``voltage_V`` (clipped to +-U_max) for ``dt_s`` seconds; return the new
        outputs."""
        if self._bank is not None:
            return self._step_with_effects(voltage_V, dt_s)
        u = self.clip_voltage(voltage_V)
        mu = check_pad_mu(self.params, self.pad_mu_profile(self.t_s + 0.5 * dt_s), 'pad_mu')
        d = self._cache.get(mu, self.screw_efficiency, dt_s)
        x = self.state
        current_integral = float(d.Aint[4] @ x + d.Bint[4, 0] * u)
        self.state = d.Ad @ x + d.Bd[:, 0] * u
        self.t_s += dt_s
        return self.sample(mu, u, u * current_integral)

    def _substep_matrices(self, mu: float, h_s: float) -> PeriodMatrices:
        key = (mu, self.screw_efficiency, h_s)
        mats = self._sub_cache.get(key)
        if mats is None:
            mats = stack_steps([substep_discretization(self.params, mu, self.screw_efficiency,
                                                       h_s)])
            self._sub_cache[key] = mats
            if len(self._sub_cache) > 64:
                self._sub_cache.popitem(last=False)
        return mats

    def _step_with_effects(self, voltage_V: float, dt_s: float) -> PlantSample:
        if not math.isfinite(voltage_V):
            raise ValueError(f'voltage={voltage_V!r}: must be finite')
        bank = self._bank
        assert bank is not None
        mu = check_pad_mu(self.params, self.pad_mu_profile(self.t_s + 0.5 * dt_s), 'pad_mu')
        emf = bank.emf(self.t_s + 0.5 * dt_s)
        if self._substeps:
            sub = self._substep_matrices(mu, dt_s / bank.fx.substeps)
            x, applied, energy, u_last = bank.integrate_period(
                self.state[:, None], np.array([float(voltage_V)]), sub, np.array([mu]), emf)
            self.state = x[:, 0]
            u, step_energy = float(applied[0]), float(energy[0])
        else:
            bound = float(emf[0]) if bank.fx.supply_on[0] else self.params.supply_voltage_max_V
            u = min(max(float(voltage_V), -bound), bound)
            d = self._cache.get(mu, self.screw_efficiency, dt_s)
            x0 = self.state
            step_energy = u * float(d.Aint[4] @ x0 + d.Bint[4, 0] * u)
            self.state = d.Ad @ x0 + d.Bd[:, 0] * u
            u_last = np.array([u])
        self.t_s += dt_s
        bank.sample(self.state[:, None], dt_s, u_last, emf)
        return self.sample(mu, u, step_energy)
