"""Bring your own law (docs/byo_controller.md): a PD on the motor angle, encoder only.

    PYTHONPATH=examples ewb-sim run --controller my_law:AnglePD --force 20000 --out out/pd
"""

import numpy as np

from ewb_controller.base import NEEDS_ENCODER, ControlOutput, per_scenario
from ewb_plant.model import motor_angle_for_clamp_force, reduced_coefficients


class AnglePD:
    """``u = q theta_d / r + K_p (theta_d - theta) - K_d omega``, with theta_d from the demand by
    eq 41 and the holding voltage of eq 39, both at the design mu_c; saturated at U_max."""

    name = 'angle-pd'
    needs = frozenset({NEEDS_ENCODER})
    array_native = True            # built from N EWBParams too, then stepped with (N,) arrays
    kp_V_per_rad = 3.0             # poles -88 +- 86j 1/s of the reduced model at mu_c
    kd_V_s_per_rad = 0.015

    def __init__(self, params, period_s):
        def design(p):
            c = reduced_coefficients(p, p.pad_mu_nominal)
            return (motor_angle_for_clamp_force(p, c.k_drive, 1.0), c.q / c.r,
                    p.supply_voltage_max_V, p.pad_mu_nominal)
        self.rad_per_N, self.hold_V_per_rad, self.u_max, self.mu_c = per_scenario(params, design)

    def reset(self):
        pass                       # no state

    def update(self, t_s, measurement, demand_N):
        theta, omega = measurement.motor_angle_rad, measurement.motor_rate_rad_s
        theta_d = self.rad_per_N * demand_N                                      # eq 41
        u_raw = (self.hold_V_per_rad * theta_d + self.kp_V_per_rad * (theta_d - theta)
                 - self.kd_V_s_per_rad * omega)
        u = np.clip(u_raw, -self.u_max, self.u_max)
        force_hat = theta / self.rad_per_N                                       # eq 35
        return ControlOutput(voltage_V=u, saturated=abs(u_raw) > self.u_max,
                             pad_mu_hat=self.mu_c + 0.0 * u, q_hat=np.nan * u,
                             clamp_force_hat_N=force_hat, brake_force_hat_N=self.mu_c * force_hat,
                             sliding_variable=np.nan * u)
