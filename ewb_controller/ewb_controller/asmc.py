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

Time-optimal law (``sliding_law='time-optimal'``; not in the paper, the default stays ``paper``)
---------------------------------------------------------------------------------------------
Why the paper's law is slow at small demands, from its own analysis: with eq 69 the sliding
variable obeys ``ds/dt = -q~ theta - k sat(s/phi)`` (eq 47, q~ = q - q_hat), and the Lyapunov
function ``V = s^2/2 + q~^2/(2 eps)`` of eq 48-50 decreases whatever surface s describes, as long
as the surface is differentiable (piecewise is enough: the equivalent control takes the slope of
the side it is on) and the control can realise it. The linear surface of eq 42/68,
``s = E' + lambda E`` (E = theta_d - theta), makes the motion on s = 0 a first-order lag:
lambda = 80 1/s takes ln(50)/80 = 49 ms to shrink any error to 2 %, whatever the supply could do.
At 30 kN the 12 V limit dominates and the lag hides in it; at 5 kN it is most of the transition
(1.9-2x the 12 V time-optimal settling, ``ewb-sim bound``). Three changes follow, each from that
analysis:

1. **The surface is the braking curve.** ``s = (omega - theta_d') - f(E)`` with f the speed from
   which braking at ``a = margin * (r U_max +- q_hat theta_d)`` (the supply's deceleration beyond
   the holding load, either direction) plus the motor's own drag ``p omega`` stops exactly on the
   target: ``f^-1(w) = w/p - (a/p^2) ln(1 + p w/a)`` (the reduced model eq 39 integrated at
   constant voltage). Near the target ``f = lambda_0 E`` (``terminal_lambda_per_s``), whichever
   is lower. With ``f = lambda E`` the surface is eq 68 and the equivalent control
   ``[p omega + q_hat theta + theta_d'' + f'(E)(theta_d' - omega)] / r`` is eq 69 term for term.
   Sliding on the curve needs ``margin`` of the available deceleration, which is what makes it
   (nearly) time-optimal and what leaves ``1 - margin`` for the model error.
2. **Reaching over the sampling period.** At 540 rad/s the motor turns 0.54 rad per 1 kHz period,
   5 % of the 5 kN angle: a continuous law that is sampled reaches the braking curve up to a
   period late and overshoots. The boundary-layer dynamics of eq 69, ``ds/dt = -(k/phi) s``, are
   imposed over the period instead: u_k makes the predicted ``s_k+1 = (1 - T k/phi) s_k``, with
   the exact ZOH response of the motor including its inductance (L_M/R_M = 0.25 ms is a quarter
   period; the reduced model's one-step prediction is off by ~15 rad/s at a voltage reversal,
   this one by ~0.15 rad/s) and ``q_hat theta`` held over the period. The output is u_k saturated
   at +-U_max: outside the layer that is the full supply, as ``k sat`` asks.
3. **Adaptation that works while saturated.** Eq 50 reads q~ from s, and by eq 47 s carries q~
   only while the reaching law holds - unsaturated, which a time-optimal transition is only at
   its very end. Before it q_hat stays at q(mu_c), so the target angle of eq 41 is off by up to
   1.8 % (mu_p 0.6) and the force stops there (the overshoot). The same term ``-q~ theta`` of
   eq 47 shows in the one-step prediction error of omega, saturated or not:
   ``omega_k - omega_hat_k = b theta_k-1 q~`` (b < 0, the held-load column of the ZOH). q_hat
   follows its normalised gradient (NLMS, ``prediction_gain`` kappa):
   ``q_hat += kappa e b theta / ((b theta)^2 + (b theta_floor)^2)``, so q~ shrinks by the factor
   ``1 - kappa (b theta)^2 / (...)`` each period (V_q = q~^2/2 decreases for 0 < kappa < 2) and
   the fixed point is eq 50's, q_hat = q at rest: Tables 1-2 (steady state) are unchanged.
   Eq 50 is not added to it (composite adaptation keeps dV/dt <= 0, but its normalised eps at
   5 kN integrates the transition's s and the overshoot rose to 1.1 %).

Measured (``tests/test_tracking.py``, README "Demand tracking"): step settling at most 1.036x
the 12 V bound (``ewb-sim bound``) at 5-30 kN, mu_p 0.2-0.6, eta_p +-10 %, overshoot <= 0.13 %;
mu-hat within 0.008 of mu_p through ABS-like modulation. The price is input energy (braking at
full reverse voltage: +76 % for a 30 kN step, +126 % at 5 kN), and the paper's equal-energy PI
comparison is defined on the paper's law: the default stays ``paper``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ewb_controller.base import (ControlOutput, Measurement, NEEDS_ENCODER, elapsed_periods,
                                 saturate, supply_limit)
from ewb_controller.estimator import ESTIMATORS, make_estimator
from ewb_controller.reference import REFERENCES, make_reference
from ewb_plant.model import motor_angle_for_clamp_force, reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['SMCConfig', 'ReducedSMC', 'SLIDING_LAWS', 'braking_curve']

#: ``paper``: linear surface (eq 42/68), eq 69, eq 50. ``time-optimal``: braking-curve surface,
#: sampled reaching, prediction-error adaptation (module docstring).
SLIDING_LAWS = ('paper', 'time-optimal')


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
    sliding_law : str
        ``paper`` (eq 42/68/69/50) or ``time-optimal`` (module docstring); the gains below apply
        to the time-optimal law only, which ignores adaptation_gain and normalised_adaptation.
    terminal_lambda_per_s : float
        Slope lambda_0 of the time-optimal surface near the target, 1/s (at most 1/period).
    braking_margin : float
        Share of the available deceleration the braking curve plans with, (0, 1].
    prediction_gain : float
        kappa of the prediction-error adaptation (NLMS), 0 <= kappa < 2; 0 freezes q-hat.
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
        'doc': "mu estimator: the paper's Taylor form (eq 62) or exact inversion.",
        'choices': ESTIMATORS})
    reference: str = dataclasses.field(default='modified', metadata={
        'doc': 'Reference shaping of the demand.', 'choices': REFERENCES})
    rise_time_s: float = dataclasses.field(default=0.2, metadata={
        'doc': 'Duration of the modified reference transition, s.', 'range': (0.001, 10.0)})
    pad_mu_min: float = dataclasses.field(default=0.0, metadata={
        'doc': 'Lower bound of the mu estimate.', 'range': (0.0, 2.0), 'runtime': True})
    pad_mu_max: float = dataclasses.field(default=1.0, metadata={
        'doc': 'Upper bound of the mu estimate.', 'range': (0.0, 2.0), 'runtime': True})
    sliding_law: str = dataclasses.field(default='paper', metadata={
        'doc': 'paper: linear surface, eq 69, eq 50 (the paper); time-optimal: braking-curve '
               'surface, sampled reaching, prediction-error adaptation (not in the paper).',
        'choices': SLIDING_LAWS})
    terminal_lambda_per_s: float = dataclasses.field(default=400.0, metadata={
        'doc': 'Time-optimal law: slope of the surface near the target, 1/s.',
        'range': (1.0, 100000.0)})
    braking_margin: float = dataclasses.field(default=0.95, metadata={
        'doc': 'Time-optimal law: share of the available deceleration the braking curve uses.',
        'range': (0.05, 1.0)})
    prediction_gain: float = dataclasses.field(default=0.2, metadata={
        'doc': 'Time-optimal law: gain of the prediction-error adaptation (NLMS); 0 freezes '
               'q-hat.', 'range': (0.0, 1.99)})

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
        if self.sliding_law not in SLIDING_LAWS:
            raise ValueError(f'sliding_law={self.sliding_law!r}: expected one of '
                             f'{", ".join(SLIDING_LAWS)}')
        if not (math.isfinite(self.terminal_lambda_per_s) and self.terminal_lambda_per_s > 0):
            raise ValueError(f'terminal_lambda_per_s={self.terminal_lambda_per_s!r}: must be a '
                             'finite number > 0')
        if not (math.isfinite(self.braking_margin) and 0.0 < self.braking_margin <= 1.0):
            raise ValueError(f'braking_margin={self.braking_margin!r}: must lie in (0, 1]')
        if not (math.isfinite(self.prediction_gain) and 0.0 <= self.prediction_gain < 2.0):
            raise ValueError(f'prediction_gain={self.prediction_gain!r}: must lie in [0, 2)')


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = a x + b u`` under a held input: the exponential of the augmented
    matrix by scaling and squaring of its Taylor series (the law's own model; the plant's
    discretisation is not the law's to use)."""
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a * dt, b * dt
    squarings = max(0, int(np.ceil(np.log2(max(np.abs(big).sum(axis=1).max(), 1e-300)))) + 2)
    scaled = big / 2.0 ** squarings
    term = np.eye(n + m)
    e = term.copy()
    for k in range(1, 20):          # ||scaled|| <= 1/4: 20 terms are exact to rounding
        term = term @ scaled / k
        e += term
    for _ in range(squarings):
        e = e @ e
    return e[:n, :n], e[:n, n:]


def _excess_of_log1p(y: float) -> float:
    """``y - ln(1 + y)`` for y >= 0, without the cancellation at small y."""
    if y < 1e-3:
        return y * y * (0.5 - y * (1.0 / 3.0 - 0.25 * y))
    return y - math.log1p(y)


def braking_curve(error_rad: float, decel: float, drag: float) -> tuple[float, float]:
    """Speed from which braking stops exactly ``error_rad`` further on, and its slope.

    Under ``omega' = -drag omega - decel`` (eq 39 at a constant braking voltage, the holding
    load taken out) a motor at speed w stops after ``w/drag - decel/drag^2 ln(1 + drag w/decel)``
    rad. Returns ``(w, dw/dE)`` for the distance ``E = error_rad >= 0``, in rad/s and 1/s.
    """
    c = drag * drag * error_rad / decel       # = y - ln(1 + y), y = drag w / decel
    if not c > 0.0:
        return 0.0, math.inf
    y = math.sqrt(2.0 * c) + 2.0 * c / 3.0 if c < 1.0 else c + math.log1p(c + math.log1p(c))
    for _ in range(30):
        # Newton on a convex function: quadratic, from either side after the first step.
        step = (_excess_of_log1p(y) - c) * (1.0 + y) / y
        y = max(y - step, 0.5 * y)
        if abs(step) <= 1e-13 * (1.0 + y):
            break
    return decel * y / drag, drag * (1.0 + y) / y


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
        self._time_optimal = cfg.sliding_law == 'time-optimal'
        if self._time_optimal:
            self._setup_prediction()
        self.reset()

    def _setup_prediction(self) -> None:
        # Motor [theta, omega, i] with inputs [u, w]: w = q_hat theta is the holding load
        # (rad/s^2, held over the period); its static limit is eq 39's p and r.
        p = self.params
        j, km = p.motor_inertia_kg_m2, p.motor_torque_constant_N_m_A
        a = np.array([[0.0, 1.0, 0.0],
                      [0.0, -p.motor_damping_N_m_s_rad / j, km / j],
                      [0.0, -km / p.motor_inductance_H,
                       -p.motor_resistance_ohm / p.motor_inductance_H]])
        b = np.array([[0.0, 0.0], [0.0, -1.0], [1.0 / p.motor_inductance_H, 0.0]])
        ad, bd = _zoh(a, b, self.period_s)
        self._pred_a = tuple(tuple(float(v) for v in row) for row in ad)
        self._pred_b = tuple(tuple(float(v) for v in row) for row in bd)
        # Above 1/T the sampled surface would alternate about the target.
        self._lambda_0 = min(self.config.terminal_lambda_per_s, 1.0 / self.period_s)
        self._contraction = max(0.0, 1.0 - self.config.boundary_layer_ratio * self.period_s)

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
        # Time-optimal law: current estimate, last command, and the prediction made for the
        # next sample (omega_hat, theta it was made at) or None.
        self._current_hat = 0.0
        self._u_prev = 0.0
        self._prediction: tuple[float, float] | None = None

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
        new._current_hat, new._u_prev = self._current_hat, self._u_prev
        if new.period_s == self.period_s and new._time_optimal and self._time_optimal:
            new._prediction = self._prediction
        return new

    def hold_voltage(self, measurement: Measurement) -> float:
        """Equilibrium voltage ``q_hat theta / r`` (saturated) that holds the measured angle
        under the current model (eq 39 at rest); holds the adaptation as well."""
        self.hold_adaptation()
        limit = supply_limit(measurement, self.u_max)
        u = saturate(self.q_hat * measurement.motor_angle_rad / self._coeffs.r, limit)
        self._u_prev = u
        return u

    def hold_adaptation(self) -> None:
        """Forget the pending adaptation increment (stale data: do not integrate on it)."""
        self._adapt_rate_prev = 0.0
        self._prediction = None

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        """One control period at time ``t_s`` (s) for a clamp-force demand in N."""
        if self._time_optimal:
            return self._update_time_optimal(t_s, measurement, demand_N)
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

    # -- time-optimal law (module docstring) -----------------------------------------------------
    def _surface(self, error: float, decel_up: float, decel_down: float) -> tuple[float, float]:
        """f(E) and f'(E) of the time-optimal surface: the braking curve, or lambda_0 E near
        the target, whichever is slower. ``decel_up`` applies below the target (E > 0)."""
        lam = self._lambda_0
        e = abs(error)
        decel = decel_up if error >= 0.0 else decel_down
        drag = self._coeffs.p
        lin = lam * e
        # The line is the slower one where its speed stops within the remaining error.
        if decel * _excess_of_log1p(drag * lin / decel) <= drag * drag * e:
            return math.copysign(lin, error), lam
        speed, slope = braking_curve(e, decel, drag)
        return math.copysign(speed, error), slope

    def _update_time_optimal(self, t_s: float, measurement: Measurement,
                             demand_N: float) -> ControlOutput:
        cfg = self.config
        c = self._coeffs
        theta = measurement.motor_angle_rad
        omega = measurement.motor_rate_rad_s
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = self._pred_a
        (b0u, b0w), (b1u, b1w), (b2u, b2w) = self._pred_b
        if (self._t_prev is None or t_s <= self._t_prev
                or elapsed_periods(t_s, self._t_prev, self.period_s) != 1):
            # First sample or a gap: no valid prediction; the electrical pole (~4/period) has
            # brought the current to the held command's.
            self._prediction = None
            self._current_hat = ((self._u_prev - self.params.motor_torque_constant_N_m_A * omega)
                                 / self.params.motor_resistance_ohm)
        elif self._prediction is not None and cfg.adaptive and cfg.prediction_gain > 0.0:
            # NLMS on the one-step prediction error of omega (item 3).
            omega_hat, theta_prev = self._prediction
            reg = b1w * theta_prev
            reg_floor = b1w * self._theta_floor
            q = self.q_hat + (cfg.prediction_gain * (omega - omega_hat) * reg
                              / (reg * reg + reg_floor * reg_floor))
            self.q_hat = min(max(q, self._q_min), self._q_max)
        self._t_prev = t_s

        ref = self.reference.update(t_s, demand_N)
        kd_hat = self.estimator.k_drive_from_q(self.q_hat)
        gain = motor_angle_for_clamp_force(self.params, kd_hat, 1.0)  # eq 41 per newton
        theta_d, theta_d_rate, theta_d_accel = gain * ref.value, gain * ref.rate, gain * ref.accel
        limit = supply_limit(measurement, self.u_max)
        q_hat = self.q_hat
        # Deceleration the supply gives beyond the holding load at the target (item 1).
        r_lim = c.r * limit
        hold = q_hat * theta_d
        decel_up = cfg.braking_margin * max(r_lim + hold, 0.1 * r_lim)
        decel_down = cfg.braking_margin * max(r_lim - hold, 0.1 * r_lim)
        f, _ = self._surface(theta_d - theta, decel_up, decel_down)
        s = (omega - theta_d_rate) - f

        # One period ahead, affine in u (item 2): x+ = A x + B [u, q_hat theta].
        i_hat = self._current_hat
        load = q_hat * theta
        theta_free = a00 * theta + a01 * omega + a02 * i_hat + b0w * load
        omega_free = a10 * theta + a11 * omega + a12 * i_hat + b1w * load
        T = self.period_s
        theta_d_next = theta_d + T * (theta_d_rate + 0.5 * T * theta_d_accel)
        rate_next = theta_d_rate + T * theta_d_accel
        s_next = self._contraction * s      # ds/dt = -(k/phi) s over one period

        def miss(u: float) -> tuple[float, float]:
            # Predicted s minus the wanted one, and its derivative in u (> 0: monotone).
            f_next, slope = self._surface(theta_d_next - (theta_free + b0u * u),
                                          decel_up, decel_down)
            return (omega_free + b1u * u) - rate_next - f_next - s_next, b1u + slope * b0u

        low, _ = miss(-limit)
        high, _ = miss(limit)
        if low >= 0.0:
            u, saturated = -limit, low > 0.0
        elif high <= 0.0:
            u, saturated = limit, high < 0.0
        else:
            saturated = False
            lo, hi = -limit, limit
            u = lo + (hi - lo) * low / (low - high)
            for _ in range(40):
                value, slope = miss(u)
                if abs(value) <= 1e-9:
                    break
                if value > 0.0:
                    hi = u
                else:
                    lo = u
                u_new = u - value / slope if slope > 0.0 and math.isfinite(slope) else lo
                u = u_new if lo < u_new < hi else 0.5 * (lo + hi)

        self._u_prev = u
        self._current_hat = a20 * theta + a21 * omega + a22 * i_hat + b2u * u + b2w * load
        self._prediction = (omega_free + b1u * u, theta)
        mu_hat = self.estimator.mu_from_q(self.q_hat)
        force_hat = self.estimator.clamp_force_estimate(self.q_hat, theta)
        return ControlOutput(
            voltage_V=u, saturated=saturated, pad_mu_hat=mu_hat, q_hat=self.q_hat,
            clamp_force_hat_N=force_hat, brake_force_hat_N=mu_hat * force_hat,
            sliding_variable=s)
