"""PI state-feedback baseline the paper compares against (Fox et al. 2007; Fig 6).

The paper gives no formula, only that it is a PI state-feedback controller designed at mu_c.
Here: state feedback on the reduced model's ``[theta_M, omega_M]`` plus an integral of the
clamp-force error from a force sensor (which is what gives it zero steady-state error at every
mu_p, as Fig 6 shows)::

    u = -K_theta theta - K_omega omega + K_i int (F_d - F_N) dt

Gains place the closed-loop poles of the reduced model at mu_c at ``omega_c * (-1, -z +- j w)``
(:func:`pi_gains`). The law takes its bandwidth; choosing it - section 6 matches the adaptive
SMC's input energy at mu_p = mu_c - is tuning, done by the simulator
(:func:`ewb_sim.tuning.energy_matched_bandwidth`), whose result at the nominal parameters is the
default here (a test keeps the two equal). Integration stops while the command is saturated
(anti-windup).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ewb_controller.base import (ControlOutput, Measurement, NEEDS_CLAMP_FORCE, NEEDS_ENCODER,
                                 elapsed_periods, saturate, supply_limit)
from ewb_plant.model import clamp_force_for_motor_angle, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['PIConfig', 'PIStateFeedback', 'pi_gains', 'NOMINAL_ENERGY_MATCHED_BANDWIDTH']

#: ``ewb_sim.tuning.energy_matched_bandwidth`` at the nominal parameters (30 kN, 1 s, 1 kHz).
NOMINAL_ENERGY_MATCHED_BANDWIDTH = 143.2


@dataclasses.dataclass(frozen=True)
class PIConfig:
    bandwidth_rad_s: float = dataclasses.field(
        default=NOMINAL_ENERGY_MATCHED_BANDWIDTH, metadata={
            'doc': 'PI baseline: closed-loop bandwidth omega_c at mu_c, rad/s (default: the '
                   "adaptive SMC's input energy at the nominal parameters, section 6).",
            'range': (0.1, 10000.0)})
    pair_damping: float = dataclasses.field(default=0.7, metadata={
        'doc': 'PI baseline: damping ratio of the complex pole pair.', 'range': (0.01, 1.0)})
    pair_ratio: float = dataclasses.field(default=1.0, metadata={
        'doc': 'PI baseline: |complex pair| / real pole.', 'range': (0.01, 100.0)})

    def __post_init__(self) -> None:
        if not (math.isfinite(self.bandwidth_rad_s) and self.bandwidth_rad_s > 0):
            raise ValueError(f'bandwidth_rad_s={self.bandwidth_rad_s!r}: must be > 0')
        if not 0 < self.pair_damping <= 1:
            raise ValueError(f'pair_damping={self.pair_damping!r}: must lie in (0, 1]')
        if not (math.isfinite(self.pair_ratio) and self.pair_ratio > 0):
            raise ValueError(f'pair_ratio={self.pair_ratio!r}: must be > 0')


def pi_gains(params: EWBParams, bandwidth_rad_s: float, pair_damping: float = 0.7,
             pair_ratio: float = 1.0) -> tuple[float, float, float]:
    """(K_theta, K_omega, K_i) placing the design-point closed loop's poles.

    Closed loop at mu_c: ``s^3 + (p + r K_w) s^2 + (q + r K_th) s + r K_i c = 0`` with
    ``c = dF_N/dtheta`` (eq 35 and 5).
    """
    co = reduced_coefficients(params, params.pad_mu_nominal)
    c = clamp_force_for_motor_angle(params, co.k_drive, 1.0)
    a = bandwidth_rad_s
    wn = pair_ratio * a
    # (s + a)(s^2 + 2 z wn s + wn^2)
    a2 = a + 2 * pair_damping * wn
    a1 = 2 * pair_damping * wn * a + wn ** 2
    a0 = a * wn ** 2
    k_omega = (a2 - co.p) / co.r
    k_theta = (a1 - co.q) / co.r
    k_i = a0 / (co.r * c)
    return k_theta, k_omega, k_i


class PIStateFeedback:
    name = 'pi'
    needs = frozenset({NEEDS_ENCODER, NEEDS_CLAMP_FORCE})

    def __init__(self, params: EWBParams, config: PIConfig | None = None,
                 period_s: float = 1e-3) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f'period_s={period_s!r}: must be > 0')
        self.params = params
        self.period_s = float(period_s)
        self.config = PIConfig() if config is None else config
        self.bandwidth_rad_s = self.config.bandwidth_rad_s
        self.k_theta, self.k_omega, self.k_i = pi_gains(
            params, self.config.bandwidth_rad_s, self.config.pair_damping,
            self.config.pair_ratio)
        self.u_max = params.supply_voltage_max_V
        self._r = reduced_coefficients(params, params.pad_mu_nominal).r
        self._q = reduced_coefficients(params, params.pad_mu_nominal).q
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._t_prev: float | None = None
        self._error_prev = 0.0
        self._saturated_prev = False

    def reconfigure(self, config: PIConfig) -> 'PIStateFeedback':
        new = PIStateFeedback(self.params, config, self.period_s)
        new._integral, new._t_prev = self._integral, self._t_prev
        new._error_prev, new._saturated_prev = self._error_prev, self._saturated_prev
        return new

    def hold_voltage(self, measurement: Measurement) -> float:
        """The design model's holding voltage ``q(mu_c) theta / r``; the integral is frozen."""
        self._error_prev = 0.0
        return saturate(self._q * measurement.motor_angle_rad / self._r,
                        supply_limit(measurement, self.u_max))

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        force = measurement.clamp_force_N
        if not math.isfinite(force):
            raise ValueError('pi needs measurement.clamp_force_N (a force sensor)')
        if self._t_prev is not None and not self._saturated_prev and t_s > self._t_prev:
            dt = elapsed_periods(t_s, self._t_prev, self.period_s) * self.period_s
            self._integral += dt * self._error_prev
        self._t_prev = t_s
        error = demand_N - force
        u_raw = (-self.k_theta * measurement.motor_angle_rad
                 - self.k_omega * measurement.motor_rate_rad_s + self.k_i * self._integral)
        limit = supply_limit(measurement, self.u_max)
        u = saturate(u_raw, limit)
        # Conditional integration: only integrate an error that would drive u out of saturation.
        self._saturated_prev = abs(u_raw) > limit and np.sign(error) == np.sign(u_raw)
        self._error_prev = error
        mu = self.params.pad_mu_nominal
        return ControlOutput(voltage_V=u, saturated=abs(u_raw) > limit, pad_mu_hat=mu,
                             q_hat=math.nan, clamp_force_hat_N=force,
                             brake_force_hat_N=mu * force, sliding_variable=math.nan)
