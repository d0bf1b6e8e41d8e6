"""Linear EWB models: the full 5th-order model (eq 1-13) and the reduced-order model (eq 29-40).

State of the full model ``x = [x_w, v_w, theta_M, omega_M, i_M]`` (m, m/s, rad, rad/s, A),
input the motor voltage ``u_M`` (V), output the clamp force ``F_N`` (N, eq 5).
State of the reduced model ``x = [theta_M, omega_M]``.

Errata applied (docs/design.md section 2): ``B = [0, 0, 0, 0, 1/L_M]^T``; the wedge row uses
``a2 = L / (2 pi)`` (eq 6), not ``L / (2 pi cos(alpha))``, so that the reduced model is the
full model's static limit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ewb_plant.params import EWBParams, check_pad_mu

__all__ = [
    'StateSpace', 'full_model', 'reduced_model', 'k_drive', 'reduced_coefficients',
    'ReducedCoefficients', 'motor_angle_for_clamp_force', 'clamp_force_for_motor_angle',
    'output_derivative_coefficients', 'STATE_NAMES', 'measurement_limits',
]

STATE_NAMES = ('wedge_position_m', 'wedge_velocity_m_s', 'motor_angle_rad',
               'motor_rate_rad_s', 'motor_current_A')


@dataclasses.dataclass(frozen=True)
class StateSpace:
    """Continuous-time LTI system ``x' = A x + B u``, ``y = C x + D u`` (python-control shape)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def nstates(self) -> int:
        return int(self.A.shape[0])

    def dynamics(self, t: float, x: np.ndarray, u: float) -> np.ndarray:
        """State derivative, with the ``f(t, x, ...)`` signature ``solve_ivp`` accepts."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nstates,):
            raise ValueError(f'state must have length {self.nstates}, got shape {x.shape}')
        return np.asarray(self.A @ x + self.B[:, 0] * u)

    def output(self, t: float, x: np.ndarray, u: float) -> float:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nstates,):
            raise ValueError(f'state must have length {self.nstates}, got shape {x.shape}')
        return float(self.C[0] @ x + self.D[0, 0] * u)

    def dc_gain(self) -> float:
        """Static gain ``-C A^-1 B + D`` (the plant must have no pole at the origin)."""
        return float((-self.C @ np.linalg.solve(self.A, self.B) + self.D)[0, 0])


def k_drive(params: EWBParams, pad_mu: float) -> float:
    """Drive stiffness ``K_D = K_C tan(alpha) (tan(alpha) - mu)`` in N/m (eq 32)."""
    t = params.tan_alpha
    return params.caliper_stiffness_N_m * t * (t - pad_mu)


def full_model(params: EWBParams, pad_mu: float, screw_efficiency: float | None = None
               ) -> StateSpace:
    """Full 5th-order EWB model (eq 12-13, with the errata of docs/design.md section 2).

    Parameters
    ----------
    params : EWBParams
        Physical constants.
    pad_mu : float
        Pad friction coefficient mu of eq 2 (the plant's mu_p).
    screw_efficiency : float, optional
        eta of eq 7; defaults to ``params.screw_efficiency``.
    """
    check_pad_mu(params, pad_mu)
    eta = params.screw_efficiency if screw_efficiency is None else float(screw_efficiency)
    if not (math.isfinite(eta) and 0.0 < eta <= 1.0):
        raise ValueError(f'screw_efficiency={eta!r}: must lie in (0, 1]')
    p = params
    t = p.tan_alpha
    lead_per_rad = p.screw_lead_m / (2.0 * math.pi)       # a2 of eq 13 (erratum 2)
    a3 = lead_per_rad / (p.motor_inertia_kg_m2 * eta)
    a4 = lead_per_rad ** 2 / (p.motor_inertia_kg_m2 * eta)
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    # eq 4 with eq 5 and eq 6: the pad friction enters only here (A21).
    A[1, 0] = ((pad_mu - t) * t * p.caliper_stiffness_N_m - p.axial_stiffness_N_m) \
        / p.wedge_mass_kg
    A[1, 1] = -p.axial_damping_N_s_m / p.wedge_mass_kg
    A[1, 2] = lead_per_rad * p.axial_stiffness_N_m / p.wedge_mass_kg
    A[1, 3] = lead_per_rad * p.axial_damping_N_s_m / p.wedge_mass_kg
    A[2, 3] = 1.0
    # eq 9 with eq 7 (screw reaction torque) and eq 10-11.
    A[3, 0] = a3 * p.axial_stiffness_N_m
    A[3, 1] = a3 * p.axial_damping_N_s_m
    A[3, 2] = -a4 * p.axial_stiffness_N_m
    A[3, 3] = -a4 * p.axial_damping_N_s_m - p.motor_damping_N_m_s_rad / p.motor_inertia_kg_m2
    A[3, 4] = p.motor_torque_constant_N_m_A / p.motor_inertia_kg_m2
    # eq 8.
    A[4, 3] = -p.motor_torque_constant_N_m_A / p.motor_inductance_H
    A[4, 4] = -p.motor_resistance_ohm / p.motor_inductance_H
    B = np.zeros((5, 1))
    B[4, 0] = 1.0 / p.motor_inductance_H                  # erratum 1
    C = np.zeros((1, 5))
    C[0, 0] = p.caliper_stiffness_N_m * t                 # eq 5
    return StateSpace(A, B, C, np.zeros((1, 1)))


@dataclasses.dataclass(frozen=True)
class ReducedCoefficients:
    """Coefficients of ``omega' = -p omega - q theta + r u`` (eq 39-40)."""

    p: float  #: 1/s
    q: float  #: 1/s^2; negative above tan(alpha): the wedge self-locks, open-loop unstable
    r: float  #: rad/s^2 per V
    ell: float  #: ``L^2 / (4 pi^2 J_M eta)`` of eq 52, m^2/(kg m^2) = 1/kg
    k_drive: float  #: K_D of eq 32, N/m


def reduced_coefficients(params: EWBParams, pad_mu: float,
                         screw_efficiency: float | None = None) -> ReducedCoefficients:
    """p, q, r of eq 40 for a given pad friction and screw efficiency."""
    check_pad_mu(params, pad_mu)
    eta = params.screw_efficiency if screw_efficiency is None else float(screw_efficiency)
    p = params
    ell = p.screw_lead_m ** 2 / (4.0 * math.pi ** 2 * p.motor_inertia_kg_m2 * eta)
    kd = k_drive(p, pad_mu)
    ka = p.axial_stiffness_N_m
    return ReducedCoefficients(
        p=p.motor_torque_constant_N_m_A ** 2 / (p.motor_inertia_kg_m2 * p.motor_resistance_ohm)
        + p.motor_damping_N_m_s_rad / p.motor_inertia_kg_m2,
        q=ell * kd * ka / (kd + ka),
        r=p.motor_torque_constant_N_m_A / (p.motor_inertia_kg_m2 * p.motor_resistance_ohm),
        ell=ell,
        k_drive=kd,
    )


def reduced_model(params: EWBParams, pad_mu: float, screw_efficiency: float | None = None
                  ) -> StateSpace:
    """Reduced-order model of eq 38: states ``[theta_M, omega_M]``, output ``F_N``."""
    c = reduced_coefficients(params, pad_mu, screw_efficiency)
    A = np.array([[0.0, 1.0], [-c.q, -c.p]])
    B = np.array([[0.0], [c.r]])
    C = np.array([[clamp_force_for_motor_angle(params, c.k_drive, 1.0), 0.0]])
    return StateSpace(A, B, C, np.zeros((1, 1)))


def clamp_force_for_motor_angle(params: EWBParams, k_drive_N_m: float,
                                motor_angle_rad: float) -> float:
    """Encoder-only clamp force ``F_N = K_C tan(alpha) K_A/(K_D+K_A) L/(2 pi) theta``
    (eq 5, 35)."""
    ka = params.axial_stiffness_N_m
    return (params.caliper_stiffness_N_m * params.tan_alpha * ka / (k_drive_N_m + ka)
            * params.screw_lead_m / (2.0 * math.pi) * motor_angle_rad)


def motor_angle_for_clamp_force(params: EWBParams, k_drive_N_m: float,
                                clamp_force_N: float) -> float:
    """Motor angle set-point ``theta_Md`` in rad for a clamp-force demand in N (eq 41)."""
    ka = params.axial_stiffness_N_m
    return (clamp_force_N * (k_drive_N_m + ka) / ka
            * 2.0 * math.pi / (params.screw_lead_m * params.caliper_stiffness_N_m
                               * params.tan_alpha))


def output_derivative_coefficients(model: StateSpace) -> tuple[np.ndarray, np.ndarray, float]:
    """Coefficients of the wedge-position derivatives from matrix powers (erratum 4).

    ``x_w^(k) = C1 A^k x`` for k <= 3 (the input first appears at the 4th derivative, relative
    degree 4) and ``x_w^(4) = C1 A^4 x + C1 A^3 B u``.

    Returns
    -------
    rows : ndarray, shape (5, 5)
        ``rows[k] = C1 A^k`` for k = 0..4; ``rows[3]`` holds h_1..h_5 of eq 21 and ``rows[4]``
        holds g_1..g_5 of eq 15.
    input_row : ndarray, shape (4,)
        ``C1 A^k B`` for k = 0..3 (zero for k < 3).
    g6 : float
        ``C1 A^3 B``, the input gain of eq 14 expressed per volt.
    """
    c1 = np.zeros(5)
    c1[0] = 1.0
    rows = np.zeros((5, 5))
    row = c1
    for k in range(5):
        rows[k] = row
        row = row @ model.A
    input_row = np.array([rows[k] @ model.B[:, 0] for k in range(4)])
    return rows, input_row, float(input_row[3])


def measurement_limits(params: EWBParams) -> tuple[float, float]:
    """(largest plausible |motor angle| rad, largest plausible |motor rate| rad/s).

    An encoder reading outside them is not a measurement of this actuator: three times the
    angle of the largest clamp force at mu = 0 (the widest angle for a force), and twice the
    no-load speed ``U_max / k_M``.
    """
    theta = 3.0 * motor_angle_for_clamp_force(params, k_drive(params, 0.0),
                                              params.max_clamp_force_N)
    omega = 2.0 * params.supply_voltage_max_V / params.motor_torque_constant_N_m_A
    return theta, omega
