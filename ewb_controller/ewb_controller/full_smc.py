"""Sliding-mode control of the full 5th-order model (eq 16-22); reproduces Fig 2-4.

The law needs the whole state (relative degree 4) and a model of A21, which contains the pad
friction. Designed at mu_c and run on a plant with mu_p != mu_c it diverges (section 2.3):
the error in A21 (~1e5) is amplified through the coefficients g and h of eq 15 and 21.
The coefficients come from matrix powers (erratum 4), see
:func:`ewb_plant.model.output_derivative_coefficients`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ewb_controller.base import ControlOutput, Measurement, NEEDS_FULL_STATE, saturate
from ewb_plant.model import full_model, output_derivative_coefficients, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['FullSMCConfig', 'FullModelSMC']


@dataclasses.dataclass(frozen=True)
class FullSMCConfig:
    """Gains of eq 16-22. ``switching_gain`` is the paper's k = 5000 (Fig 4), m/s^4."""

    lambda_per_s: float = 40.0
    switching_gain: float = 5000.0
    boundary_layer: float = 0.0   #: 0 gives the paper's sgn(s); > 0 gives sat(s/phi), m/s^3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lambda_per_s) and self.lambda_per_s > 0):
            raise ValueError(f'lambda_per_s={self.lambda_per_s!r}: must be > 0')
        if not (math.isfinite(self.switching_gain) and self.switching_gain >= 0):
            raise ValueError(f'switching_gain={self.switching_gain!r}: must be >= 0')
        if not (math.isfinite(self.boundary_layer) and self.boundary_layer >= 0):
            raise ValueError(f'boundary_layer={self.boundary_layer!r}: must be >= 0')


class FullModelSMC:
    """eq 22: ``g6 u = -(g + 3 lambda h + 3 lambda^2 A2 + lambda^3 e2) x - k sgn(s)``."""

    name = 'full-smc'
    needs = frozenset({NEEDS_FULL_STATE})

    def __init__(self, params: EWBParams, config: FullSMCConfig | None = None,
                 period_s: float = 1e-3) -> None:
        self.params = params
        self.period_s = float(period_s)
        co = reduced_coefficients(params, params.pad_mu_nominal)
        self._hold_gain = co.q / co.r
        self.config = FullSMCConfig() if config is None else config
        lam = self.config.lambda_per_s
        model = full_model(params, params.pad_mu_nominal)   # the controller's mu_c
        rows, _, self.g6 = output_derivative_coefficients(model)
        # s = (d/dt + lambda)^3 (x_w - x_wd) for a step x_wd (eq 16-17).
        self._s_row = rows[3] + 3 * lam * rows[2] + 3 * lam ** 2 * rows[1] + lam ** 3 * rows[0]
        self._u_row = -(rows[4] + 3 * lam * rows[3] + 3 * lam ** 2 * rows[2]
                        + lam ** 3 * rows[1]) / self.g6
        self._force_per_m = params.caliper_stiffness_N_m * params.tan_alpha
        self.u_max = params.supply_voltage_max_V

    def reset(self) -> None:
        pass

    def reconfigure(self, config: FullSMCConfig) -> 'FullModelSMC':
        return FullModelSMC(self.params, config, self.period_s)

    def hold_voltage(self, measurement: Measurement) -> float:
        return saturate(self._hold_gain * measurement.motor_angle_rad, self.u_max)

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        x = measurement.full_state
        if x is None:
            raise ValueError('full-smc needs measurement.full_state (all five states)')
        cfg = self.config
        x_wd = demand_N / self._force_per_m                 # eq 5
        s = float(self._s_row @ x) - cfg.lambda_per_s ** 3 * x_wd
        if cfg.boundary_layer > 0:
            switch = saturate(s / cfg.boundary_layer, 1.0)
        else:
            switch = float(np.sign(s))
        u_raw = float(self._u_row @ x) - cfg.switching_gain * switch / self.g6
        u = saturate(u_raw, self.u_max)
        force = self._force_per_m * float(x[0])
        mu = self.params.pad_mu_nominal
        return ControlOutput(voltage_V=u, saturated=abs(u_raw) > self.u_max, pad_mu_hat=mu,
                             q_hat=math.nan, clamp_force_hat_N=force,
                             brake_force_hat_N=mu * force, sliding_variable=s)
