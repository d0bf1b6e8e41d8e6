"""PI state-feedback baseline the paper compares against (Fox et al. 2007; Fig 6).

The paper gives no formula, only that it is a PI state-feedback controller designed at mu_c.
Here: state feedback on the reduced model's ``[theta_M, omega_M]`` plus an integral of the
clamp-force error from a force sensor (which is what gives it zero steady-state error at every
mu_p, as Fig 6 shows)::

    u = -K_theta theta - K_omega omega + K_i int (F_d - F_N) dt

Gains place the closed-loop poles of the reduced model at mu_c at ``omega_c * (-1, -z +- j w)``.
As section 6 says, the bandwidth ``omega_c`` is chosen so that at mu_p = mu_c the baseline uses
the same input energy as the adaptive SMC (:func:`energy_matched_bandwidth`). Integration stops
while the command is saturated (anti-windup).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ewb_controller.base import (ControlOutput, Measurement, NEEDS_CLAMP_FORCE, NEEDS_ENCODER,
                                 saturate)
from ewb_plant.model import clamp_force_for_motor_angle, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['PIConfig', 'PIStateFeedback', 'pi_gains', 'energy_matched_bandwidth']


@dataclasses.dataclass(frozen=True)
class PIConfig:
    """``bandwidth_rad_s`` None means: match the adaptive SMC's input energy at mu_c."""

    bandwidth_rad_s: float | None = None
    pair_damping: float = 0.7      #: damping ratio of the complex pole pair
    pair_ratio: float = 1.0        #: |complex pair| / real pole

    def __post_init__(self) -> None:
        if self.bandwidth_rad_s is not None and not (
                math.isfinite(self.bandwidth_rad_s) and self.bandwidth_rad_s > 0):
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

    def __init__(self, params: EWBParams, config: PIConfig | None = None) -> None:
        self.params = params
        self.config = PIConfig() if config is None else config
        bw = self.config.bandwidth_rad_s
        if bw is None:
            bw = energy_matched_bandwidth(params, self.config.pair_damping,
                                          self.config.pair_ratio)
        self.bandwidth_rad_s = bw
        self.k_theta, self.k_omega, self.k_i = pi_gains(
            params, bw, self.config.pair_damping, self.config.pair_ratio)
        self.u_max = params.supply_voltage_max_V
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._t_prev: float | None = None
        self._error_prev = 0.0
        self._saturated_prev = False

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        force = measurement.clamp_force_N
        if not math.isfinite(force):
            raise ValueError('pi needs measurement.clamp_force_N (a force sensor)')
        if self._t_prev is not None and not self._saturated_prev:
            self._integral += (t_s - self._t_prev) * self._error_prev
        self._t_prev = t_s
        error = demand_N - force
        u_raw = (-self.k_theta * measurement.motor_angle_rad
                 - self.k_omega * measurement.motor_rate_rad_s + self.k_i * self._integral)
        u = saturate(u_raw, self.u_max)
        # Conditional integration: only integrate an error that would drive u out of saturation.
        self._saturated_prev = abs(u_raw) > self.u_max and np.sign(error) == np.sign(u_raw)
        self._error_prev = error
        mu = self.params.pad_mu_nominal
        return ControlOutput(voltage_V=u, voltage_unsaturated_V=u_raw,
                             saturated=abs(u_raw) > self.u_max, pad_mu_hat=mu,
                             clamp_force_hat_N=force, brake_force_hat_N=mu * force,
                             reference_N=demand_N, motor_angle_ref_rad=math.nan,
                             sliding_variable=math.nan)


@functools.lru_cache(maxsize=16)
def energy_matched_bandwidth(params: EWBParams, pair_damping: float = 0.7,
                             pair_ratio: float = 1.0, demand_N: float = 30000.0,
                             duration_s: float = 1.0, rate_hz: float = 1000.0) -> float:
    """Bandwidth at which the baseline's input energy at mu_p = mu_c, step reference, equals
    the adaptive SMC's (section 6: "consume the same input energy"), found by bisection."""
    # Imported here: the runner imports the laws, not the other way round.
    from ewb_controller.asmc import ReducedSMC, SMCConfig
    from ewb_controller.sim.metrics import compute_metrics
    from ewb_controller.sim.runner import Scenario, constant_demand, simulate
    from ewb_plant.simulator import EWBSimulator

    scenario = Scenario(duration_s, rate_hz)
    mu = params.pad_mu_nominal

    def energy(ctrl) -> float:
        trace = simulate(EWBSimulator(params, mu), ctrl, constant_demand(demand_N), scenario)
        return compute_metrics(trace)['input_energy_J']

    target = energy(ReducedSMC(params, SMCConfig(reference='step')))
    lo, hi = 1.0, 400.0
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        e = energy(PIStateFeedback(params, PIConfig(mid, pair_damping, pair_ratio)))
        if e < target:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-4:
            break
    return math.sqrt(lo * hi)
