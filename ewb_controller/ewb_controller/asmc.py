"""Encoder-only sliding-mode control of the reduced model, adaptive (eq 45, 50, 69) or not (44).

Control law (eq 69, with eq 45's q-hat)::

    s = (omega - theta_d') + lambda (theta - theta_d)                      (eq 68)
    u = [(p - lambda) omega + q_hat theta - k sat(s/phi) + theta_d'' + lambda theta_d'] / r
    dq_hat/dt = -eps s theta                                               (eq 50, erratum 3)

Departures from the paper, each a standard practice the paper leaves open:

* ``sat(s/phi)`` instead of ``sgn(s)`` (section 4 suggests it) to avoid chattering;
* the command is saturated at +-U_max and adaptation is frozen while it is (anti-windup);
* q-hat is projected onto the interval that maps to [mu_min, mu_max], so the estimate stays sane;
* optional normalised adaptation ``eps_eff = eps (theta_norm / theta_d)^2``: the fixed-eps rate
  scales with theta^2, ~40x slower at 5 kN than at 30 kN; normalising keeps the 30 kN tuning at
  every demand level (DESIGN.md section 3).
"""

from __future__ import annotations

import dataclasses
import math

from ewb_controller.base import (ControlOutput, Measurement, NEEDS_ENCODER, elapsed_periods,
                                 saturate, supply_limit)
from ewb_controller.estimator import ESTIMATORS, make_estimator
from ewb_controller.reference import REFERENCES, make_reference
from ewb_plant.model import motor_angle_for_clamp_force, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['SMCConfig', 'ReducedSMC']


@dataclasses.dataclass(frozen=True)
class SMCConfig:
    """Gains and options of the reduced-model SMC (defaults: DESIGN.md section 3, 1 kHz).

    Parameters
    ----------
    lambda_per_s : float
        Sliding-surface bandwidth lambda of eq 42, 1/s.
    switching_gain : float or None
        k of eq 44, rad/s^2; ``None`` means ``r * U_max``.
    boundary_layer_ratio : float
        phi = k / ratio, the boundary layer of sat(s/phi), rad/s.
    adaptation_gain : float
        eps of eq 47-50 (at ``adaptation_reference_force_N`` when normalised).
    normalised_adaptation : bool
        Scale eps by (theta_norm / theta_d)^2 (not in the paper).
    adaptation_reference_force_N : float
        Clamp force whose motor angle is theta_norm.
    adaptation_floor_force_N : float
        Below this demand the normalisation stops growing (avoids dividing by ~0).
    adaptive : bool
        False gives the fixed-q SMC of eq 44.
    estimator : str
        ``taylor`` (eq 62) or ``exact``.
    reference : str
        ``step`` or ``modified`` (section 6.3).
    rise_time_s : float
        Duration of the modified reference's transition.
    pad_mu_min, pad_mu_max : float
        Bounds the mu estimate is kept in (projection of q-hat).
    """

    lambda_per_s: float = dataclasses.field(default=80.0, metadata={
        'doc': 'Sliding-surface bandwidth lambda (eq 42), 1/s.', 'range': (1.0, 1000.0),
        'runtime': True})
    switching_gain: float | None = None
    boundary_layer_ratio: float = dataclasses.field(default=600.0, metadata={
        'doc': 'phi = k / ratio, the boundary layer of sat(s/phi).', 'range': (1.0, 10000.0),
        'runtime': True})
    adaptation_gain: float = dataclasses.field(default=10.0, metadata={
        'doc': 'Adaptation gain epsilon (eq 50).', 'range': (0.0, 1000.0), 'runtime': True})
    normalised_adaptation: bool = dataclasses.field(default=True, metadata={
        'doc': 'Scale epsilon by (theta_norm / theta_d)^2 (not in the paper): every demand '
               'adapts as fast as 30 kN.'})
    adaptation_reference_force_N: float = dataclasses.field(default=30000.0, metadata={
        'doc': 'Clamp force whose motor angle is theta_norm, N.', 'range': (1.0, 1.0e6)})
    adaptation_floor_force_N: float = dataclasses.field(default=1000.0, metadata={
        'doc': 'Below this demand the normalisation stops growing, N.', 'range': (1.0, 1.0e6)})
    adaptive: bool = True
    estimator: str = dataclasses.field(default='taylor', metadata={
        'doc': 'mu estimator: the paper\'s Taylor form (eq 62) or exact inversion.',
        'choices': ESTIMATORS})
    reference: str = dataclasses.field(default='modified', metadata={
        'doc': 'Reference shaping of the demand.', 'choices': REFERENCES})
    rise_time_s: float = dataclasses.field(default=0.2, metadata={
        'doc': 'Duration of the modified reference transition, s.', 'range': (0.001, 10.0)})
    pad_mu_min: float = dataclasses.field(default=0.0, metadata={
        'doc': 'Lower bound of the mu estimate.', 'range': (0.0, 2.0), 'runtime': True})
    pad_mu_max: float = dataclasses.field(default=1.0, metadata={
        'doc': 'Upper bound of the mu estimate.', 'range': (0.0, 2.0), 'runtime': True})

    def __post_init__(self) -> None:
        positive = ('lambda_per_s', 'boundary_layer_ratio', 'adaptation_reference_force_N',
                    'adaptation_floor_force_N', 'rise_time_s')
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name}={value!r}: must be a finite number > 0')
        if not (math.isfinite(self.adaptation_gain) and self.adaptation_gain >= 0.0):
            raise ValueError(f'adaptation_gain={self.adaptation_gain!r}: must be >= 0')
        if self.switching_gain is not None and not (
                math.isfinite(self.switching_gain) and self.switching_gain > 0.0):
            raise ValueError(f'switching_gain={self.switching_gain!r}: must be > 0')
        if not (0.0 <= self.pad_mu_min < self.pad_mu_max):
            raise ValueError(f'pad_mu_min={self.pad_mu_min!r}, pad_mu_max={self.pad_mu_max!r}: '
                             'need 0 <= pad_mu_min < pad_mu_max')
        if self.estimator not in ESTIMATORS:
            raise ValueError(f'estimator={self.estimator!r}: expected one of '
                             f'{", ".join(ESTIMATORS)}')
        if self.reference not in REFERENCES:
            raise ValueError(f'reference={self.reference!r}: expected one of '
                             f'{", ".join(REFERENCES)}')


class ReducedSMC:
    """Adaptive (default) or fixed sliding-mode controller on the reduced model.

    Parameters
    ----------
    params : EWBParams
        Design parameters; the controller uses ``pad_mu_nominal`` (mu_c) and
        ``screw_efficiency`` (eta_c) as its model.
    config : SMCConfig
        Gains and options.
    period_s : float
        The control period (1 / rate): adaptation integrates over whole periods of it.
    """

    needs = frozenset({NEEDS_ENCODER})

    def __init__(self, params: EWBParams, config: SMCConfig | None = None,
                 period_s: float = 1e-3) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f'period_s={period_s!r}: must be > 0')
        self.params = params
        self.period_s = float(period_s)
        self.config = SMCConfig() if config is None else config
        cfg = self.config
        self.name = 'asmc' if cfg.adaptive else 'smc'
        self._coeffs = reduced_coefficients(params, params.pad_mu_nominal)
        self.u_max = params.supply_voltage_max_V
        self.k = self._coeffs.r * self.u_max if cfg.switching_gain is None else cfg.switching_gain
        self.phi = self.k / cfg.boundary_layer_ratio
        self.estimator = make_estimator(cfg.estimator, params)
        self.reference = make_reference(cfg.reference, cfg.rise_time_s)
        # q decreases with mu, so mu_max gives the lower bound on q-hat.
        self._q_min = self.estimator.q_from_mu(min(cfg.pad_mu_max, self._mu_domain_max()))
        self._q_max = self.estimator.q_from_mu(cfg.pad_mu_min)
        self._theta_norm = motor_angle_for_clamp_force(
            params, self.estimator.k_drive_origin, cfg.adaptation_reference_force_N)
        self._theta_floor = motor_angle_for_clamp_force(
            params, self.estimator.k_drive_origin, cfg.adaptation_floor_force_N)
        self.reset()

    def _mu_domain_max(self) -> float:
        # Largest mu with K_D + K_A > 0 (eq 35), less a margin.
        p = self.params
        t = p.tan_alpha
        return t + 0.99 * p.axial_stiffness_N_m / (p.caliper_stiffness_N_m * t)

    def reset(self) -> None:
        """Back to the design point: q-hat = q(mu_0), reference at zero."""
        self.q_hat = self.estimator.q_origin
        self.reference.reset()
        self._t_prev: float | None = None
        self._adapt_rate_prev = 0.0

    @property
    def pad_mu_hat(self) -> float:
        return self.estimator.mu_from_q(self.q_hat)

    def reconfigure(self, config: SMCConfig) -> 'ReducedSMC':
        """A law with new gains that carries on from this one: same q-hat (re-projected onto
        the new bounds), same reference motion, same time base. ``adaptive`` is kept."""
        new = ReducedSMC(self.params, dataclasses.replace(config, adaptive=self.config.adaptive),
                         self.period_s)
        new.q_hat = min(max(self.q_hat, new._q_min), new._q_max)
        new.reference = self.reference
        new._t_prev = self._t_prev
        return new

    def hold_voltage(self, measurement: Measurement) -> float:
        """Equilibrium voltage ``q_hat theta / r`` (saturated) that holds the measured angle
        under the current model (eq 39 at rest); holds the adaptation as well."""
        self.hold_adaptation()
        limit = supply_limit(measurement, self.u_max)
        return saturate(self.q_hat * measurement.motor_angle_rad / self._coeffs.r, limit)

    def hold_adaptation(self) -> None:
        """Forget the pending adaptation increment (stale data: do not integrate on it)."""
        self._adapt_rate_prev = 0.0

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        """One control period at time ``t_s`` (s) for a clamp-force demand in N."""
        cfg = self.config
        c = self._coeffs
        theta = measurement.motor_angle_rad
        omega = measurement.motor_rate_rad_s
        if self._t_prev is not None and cfg.adaptive and t_s > self._t_prev:
            # Explicit Euler of eq 50 over the periods that just ended (the configured period,
            # not the stamps' difference).
            dt = elapsed_periods(t_s, self._t_prev, self.period_s) * self.period_s
            q = self.q_hat + dt * self._adapt_rate_prev
            self.q_hat = min(max(q, self._q_min), self._q_max)
        self._t_prev = t_s

        ref = self.reference.update(t_s, demand_N)
        kd_hat = self.estimator.k_drive_from_q(self.q_hat)
        gain = motor_angle_for_clamp_force(self.params, kd_hat, 1.0)  # eq 41 per newton
        theta_d, theta_d_rate, theta_d_accel = gain * ref.value, gain * ref.rate, gain * ref.accel

        s = (omega - theta_d_rate) + cfg.lambda_per_s * (theta - theta_d)        # eq 68
        switching = saturate(s / self.phi, 1.0)
        u_raw = ((c.p - cfg.lambda_per_s) * omega + self.q_hat * theta - self.k * switching
                 + theta_d_accel + cfg.lambda_per_s * theta_d_rate) / c.r          # eq 69
        limit = supply_limit(measurement, self.u_max)
        u = saturate(u_raw, limit)
        saturated = abs(u_raw) > limit

        if cfg.adaptive and not saturated:
            eps = cfg.adaptation_gain
            if cfg.normalised_adaptation:
                eps *= (self._theta_norm / max(abs(theta_d), self._theta_floor)) ** 2
            self._adapt_rate_prev = -eps * s * theta                             # eq 50
        else:
            self._adapt_rate_prev = 0.0

        mu_hat = self.estimator.mu_from_q(self.q_hat)
        force_hat = self.estimator.clamp_force_estimate(self.q_hat, theta)
        return ControlOutput(
            voltage_V=u, saturated=saturated, pad_mu_hat=mu_hat, q_hat=self.q_hat,
            clamp_force_hat_N=force_hat, brake_force_hat_N=mu_hat * force_hat,
            sliding_variable=s)
