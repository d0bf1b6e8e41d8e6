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
  every demand level.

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

One law, one run or N scenarios
-------------------------------
:class:`ReducedSMC` is array-native (:mod:`ewb_controller.base`): ``ReducedSMC(params, config,
period_s)`` with one ``EWBParams`` steps one run on floats (the controller node, ``ewb-sim run``);
with a sequence of N it steps N scenarios on ndarrays of shape (N,), each with its own design
values, state and reference plan (the batch of ``ewb-sim sweep``). Both are the same code: what
depends on a scenario's value is a mask (``where``), the Newton iterations of the braking curve
and of the sampled reaching law run until every scenario has converged and freeze each one that
has, so that a scenario's numbers are those of its single run, to the bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence, overload

import numpy as np

from ewb_controller.base import (ArrayOps, BoolArray, ControlOutput, FloatArray, Measurement,
                                 NEEDS_ENCODER, Ops, ScalarOps, elapsed_periods, ops_for,
                                 per_scenario, scenario_count)
from ewb_controller.estimator import ESTIMATORS, make_estimator
from ewb_controller.reference import REFERENCES, make_reference
from ewb_plant.model import reduced_coefficients
from ewb_plant.params import EWBParams

__all__ = ['SMCConfig', 'ReducedSMC', 'SLIDING_LAWS', 'braking_curve']

#: ``paper``: linear surface (eq 42/68), eq 69, eq 50. ``time-optimal``: braking-curve surface,
#: sampled reaching, prediction-error adaptation (module docstring).
SLIDING_LAWS = ('paper', 'time-optimal')


@dataclasses.dataclass(frozen=True)
class SMCConfig:
    """Gains and options of the reduced-model SMC (defaults tuned for the nominal parameters at
    1 kHz).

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


def _excess_of_log1p(m: Ops, y: Any) -> Any:
    """``y - ln(1 + y)`` for y >= 0, without the cancellation at small y."""
    return m.where(y < 1e-3, y * y * (0.5 - y * (1.0 / 3.0 - 0.25 * y)), y - m.log1p(y))


def _braking_curve(m: Ops, error_rad: Any, decel: Any, drag: Any, wanted: Any
                   ) -> tuple[Any, Any]:
    """:func:`braking_curve` on floats or arrays; Newton only where ``wanted`` (elsewhere the
    values are a first guess, for the caller to mask out)."""
    c = drag * drag * error_rad / decel       # = y - ln(1 + y), y = drag w / decel
    ok = c > 0.0
    c = m.where(ok, c, 1.0)                   # no curve at E = 0: a stand-in, nothing divides by 0
    y = m.where(c < 1.0, m.sqrt(2.0 * c) + 2.0 * c / 3.0, c + m.log1p(c + m.log1p(c)))
    active = ok & wanted
    for _ in range(30):
        if not m.any(active):
            break
        # Newton on a convex function: quadratic, from either side after the first step.
        step = (_excess_of_log1p(m, y) - c) * (1.0 + y) / y
        y_next = m.maximum(y - step, 0.5 * y)
        y = m.where(active, y_next, y)
        active = active & m.logical_not(abs(step) <= 1e-13 * (1.0 + y_next))
    return m.where(ok, decel * y / drag, 0.0), m.where(ok, drag * (1.0 + y) / y, m.inf)


def braking_curve(error_rad: Any, decel: Any, drag: Any) -> tuple[Any, Any]:
    """Speed from which braking stops exactly ``error_rad`` further on, and its slope.

    Under ``omega' = -drag omega - decel`` (eq 39 at a constant braking voltage, the holding
    load taken out) a motor at speed w stops after ``w/drag - decel/drag^2 ln(1 + drag w/decel)``
    rad. Returns ``(w, dw/dE)`` for the distance ``E = error_rad >= 0``, in rad/s and 1/s
    (``(0, inf)`` at E = 0); floats, or ndarrays where any argument is one.
    """
    array = any(isinstance(v, np.ndarray) for v in (error_rad, decel, drag))
    return _braking_curve(ArrayOps if array else ScalarOps, error_rad, decel, drag, True)


class ReducedSMC:
    """Adaptive (default) or fixed sliding-mode controller on the reduced model.

    Array-native: one implementation steps one run or N scenarios (:mod:`ewb_controller.base`).

    Parameters
    ----------
    params : EWBParams or sequence of EWBParams
        Design parameters; the controller uses ``pad_mu_nominal`` (mu_c) and
        ``screw_efficiency`` (eta_c) as its model. One ``EWBParams``: one run, ``update``
        takes and returns floats. A sequence of N: N scenarios, each with its own design values
        (e.g. a swept caliper stiffness) and its own state and reference plan; ``update`` then
        takes a :class:`~ewb_controller.base.Measurement` and a demand of ndarrays of shape (N,)
        and returns a :class:`~ewb_controller.base.ControlOutput` of them.
    config : SMCConfig
        Gains and options (the same for every scenario).
    period_s : float
        The control period (1 / rate): adaptation integrates over whole periods of it.
    """

    needs = frozenset({NEEDS_ENCODER})
    array_native = True

    def __init__(self, params: EWBParams | Sequence[EWBParams], config: SMCConfig | None = None,
                 period_s: float = 1e-3) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f'period_s={period_s!r}: must be > 0')
        self.params = params
        self.size = scenario_count(params)
        self._ops: Ops = ops_for(params)
        self.period_s = float(period_s)
        self.config = SMCConfig() if config is None else config
        cfg = self.config
        self.name = 'asmc' if cfg.adaptive else 'smc'
        self.estimator = make_estimator(cfg.estimator, params)
        self.reference = make_reference(cfg.reference, cfg.rise_time_s, self.size)

        def design(p: EWBParams) -> tuple[float, ...]:
            c = reduced_coefficients(p, p.pad_mu_nominal)
            u_max = p.supply_voltage_max_V
            k = c.r * u_max if cfg.switching_gain is None else cfg.switching_gain
            # Largest mu with K_D + K_A > 0 (eq 35), less a margin.
            t = p.tan_alpha
            mu_domain_max = t + 0.99 * p.axial_stiffness_N_m / (p.caliper_stiffness_N_m * t)
            return (c.p, c.r, k, k / cfg.boundary_layer_ratio, u_max,
                    min(cfg.pad_mu_max, mu_domain_max), p.motor_torque_constant_N_m_A,
                    p.motor_resistance_ohm)
        (self._p, self._r, self.k, self.phi, self.u_max, mu_top, self._km,
         self._rm) = per_scenario(params, design)
        self._minus_u_max = -self.u_max
        est = self.estimator
        # q decreases with mu, so mu_max gives the lower bound on q-hat.
        self._q_min = est.q_from_mu(mu_top)
        self._q_max = est.q_from_mu(cfg.pad_mu_min)
        self._theta_norm = est.motor_angle_for_force(est.k_drive_origin,
                                                     cfg.adaptation_reference_force_N)
        self._theta_floor = est.motor_angle_for_force(est.k_drive_origin,
                                                      cfg.adaptation_floor_force_N)
        self._time_optimal = cfg.sliding_law == 'time-optimal'
        if self._time_optimal:
            self._setup_prediction()
        self.reset()

    def _setup_prediction(self) -> None:
        period = self.period_s

        def design(p: EWBParams) -> tuple[float, ...]:
            # Motor [theta, omega, i] with inputs [u, w]: w = q_hat theta is the holding load
            # (rad/s^2, held over the period); its static limit is eq 39's p and r.
            j, km = p.motor_inertia_kg_m2, p.motor_torque_constant_N_m_A
            a = np.array([[0.0, 1.0, 0.0],
                          [0.0, -p.motor_damping_N_m_s_rad / j, km / j],
                          [0.0, -km / p.motor_inductance_H,
                           -p.motor_resistance_ohm / p.motor_inductance_H]])
            b = np.array([[0.0, 0.0], [0.0, -1.0], [1.0 / p.motor_inductance_H, 0.0]])
            ad, bd = _zoh(a, b, period)
            return (*(float(v) for v in ad.ravel()), *(float(v) for v in bd.ravel()))
        values = per_scenario(self.params, design)
        self._pred_a, self._pred_b = values[:9], values[9:]
        # Above 1/T the sampled surface would alternate about the target.
        self._lambda_0 = min(self.config.terminal_lambda_per_s, 1.0 / period)
        self._contraction = max(0.0, 1.0 - self.config.boundary_layer_ratio * period)

    def reset(self) -> None:
        """Back to the design point: q-hat = q(mu_0), reference at zero."""
        self.q_hat: Any = self.estimator.q_origin
        self.reference.reset()
        self._t_prev: float | None = None
        self._adapt_rate_prev: Any = 0.0
        # Time-optimal law: current estimate, last command, and the prediction made for the
        # next sample (omega_hat, theta it was made at) or None.
        self._current_hat: Any = 0.0
        self._u_prev: Any = 0.0
        self._prediction: tuple[Any, Any] | None = None

    @property
    def pad_mu_hat(self) -> Any:
        return self.estimator.mu_from_q(self.q_hat)

    def reconfigure(self, config: SMCConfig) -> 'ReducedSMC':
        """A law with new gains that carries on from this one: same q-hat (re-projected onto
        the new bounds), same reference motion, same time base. ``adaptive`` is kept."""
        new = ReducedSMC(self.params, dataclasses.replace(config, adaptive=self.config.adaptive),
                         self.period_s)
        new.q_hat = new._ops.clip(self.q_hat, new._q_min, new._q_max)
        new.reference = self.reference
        new._t_prev = self._t_prev
        new._current_hat, new._u_prev = self._current_hat, self._u_prev
        if new.period_s == self.period_s and new._time_optimal and self._time_optimal:
            new._prediction = self._prediction
        return new

    def _limits(self, measurement: Measurement[Any]) -> tuple[Any, Any]:
        """(-limit, limit), the saturation levels: the measured supply where there is one,
        else U_max."""
        m = self._ops
        v = measurement.supply_voltage_V
        measured = m.isfinite(v) & (v > 0.0)
        if not m.any(measured):
            return self._minus_u_max, self.u_max
        limit = m.where(measured, m.minimum(v, self.u_max), self.u_max)
        return -limit, limit

    def hold_voltage(self, measurement: Measurement[Any]) -> Any:
        """Equilibrium voltage ``q_hat theta / r`` (saturated) that holds the measured angle
        under the current model (eq 39 at rest); holds the adaptation as well."""
        self.hold_adaptation()
        low, high = self._limits(measurement)
        u = self._ops.clip(self.q_hat * measurement.motor_angle_rad / self._r, low, high)
        self._u_prev = u
        return u

    def hold_adaptation(self) -> None:
        """Forget the pending adaptation increment (stale data: do not integrate on it)."""
        self._adapt_rate_prev = 0.0
        self._prediction = None

    @overload
    def update(self, t_s: float, measurement: Measurement[float],
               demand_N: float) -> ControlOutput[float, bool]: ...

    @overload
    def update(self, t_s: float, measurement: Measurement[FloatArray],
               demand_N: FloatArray) -> ControlOutput[FloatArray, BoolArray]: ...

    def update(self, t_s: float, measurement: Measurement[Any],
               demand_N: Any) -> ControlOutput[Any, Any]:
        """One control period at time ``t_s`` (s) for a clamp-force demand in N (floats, or
        ndarrays of shape (N,) for a law built for N scenarios)."""
        if self._time_optimal:
            return self._update_time_optimal(t_s, measurement, demand_N)
        m = self._ops
        cfg = self.config
        lam = cfg.lambda_per_s
        theta = measurement.motor_angle_rad
        omega = measurement.motor_rate_rad_s
        if self._t_prev is not None and cfg.adaptive and t_s > self._t_prev:
            # Explicit Euler of eq 50 over the periods that just ended (the configured period,
            # not the stamps' difference).
            dt = elapsed_periods(t_s, self._t_prev, self.period_s) * self.period_s
            self.q_hat = m.clip(self.q_hat + dt * self._adapt_rate_prev, self._q_min,
                                self._q_max)
        self._t_prev = t_s

        ref = self.reference.update(t_s, demand_N)
        est = self.estimator
        kd_hat = est.k_drive_from_q(self.q_hat)
        gain = est.motor_angle_per_newton(kd_hat)                      # eq 41
        theta_d, theta_d_rate, theta_d_accel = gain * ref.value, gain * ref.rate, gain * ref.accel

        s = (omega - theta_d_rate) + lam * (theta - theta_d)                    # eq 68
        switching = m.clip(s / self.phi, -1.0, 1.0)
        u_raw = ((self._p - lam) * omega + self.q_hat * theta - self.k * switching
                 + theta_d_accel + lam * theta_d_rate) / self._r                 # eq 69
        minus_limit, limit = self._limits(measurement)
        u = m.clip(u_raw, minus_limit, limit)
        saturated = abs(u_raw) > limit

        if cfg.adaptive:
            eps = cfg.adaptation_gain
            if cfg.normalised_adaptation:
                ratio = self._theta_norm / m.maximum(abs(theta_d), self._theta_floor)
                eps = eps * (ratio * ratio)
            self._adapt_rate_prev = m.where(saturated, 0.0, -eps * s * theta)    # eq 50
        else:
            self._adapt_rate_prev = 0.0
        return self._output(u, saturated, kd_hat, theta, s)

    def _output(self, u: Any, saturated: Any, kd_hat: Any, theta: Any,
                s: Any) -> ControlOutput[Any, Any]:
        est = self.estimator
        mu_hat = est.mu_from_k_drive(kd_hat)
        force_hat = est.clamp_force_for_angle(kd_hat, theta)
        return ControlOutput(
            voltage_V=u, saturated=saturated, pad_mu_hat=mu_hat, q_hat=self.q_hat,
            clamp_force_hat_N=force_hat, brake_force_hat_N=mu_hat * force_hat,
            sliding_variable=s)

    # -- time-optimal law (module docstring) -----------------------------------------------------
    def _surface(self, error: Any, decel_up: Any, decel_down: Any,
                 wanted: Any) -> tuple[Any, Any]:
        """f(E) and f'(E) of the time-optimal surface: the braking curve, or lambda_0 E near
        the target, whichever is slower. ``decel_up`` applies below the target (E > 0). Exact
        where ``wanted`` only (the others are being masked out by the caller)."""
        m = self._ops
        lam = self._lambda_0
        e = abs(error)
        decel = m.where(error >= 0.0, decel_up, decel_down)
        drag = self._p
        lin = lam * e
        # The line is the slower one where its speed stops within the remaining error.
        line = decel * _excess_of_log1p(m, drag * lin / decel) <= drag * drag * e
        curve = wanted & m.logical_not(line)
        if not m.any(curve):
            return m.copysign(lin, error), lam
        speed, slope = _braking_curve(m, e, decel, drag, curve)
        return m.copysign(m.where(line, lin, speed), error), m.where(line, lam, slope)

    def _update_time_optimal(self, t_s: float, measurement: Measurement[Any],
                             demand_N: Any) -> ControlOutput[Any, Any]:
        m = self._ops
        cfg = self.config
        theta = measurement.motor_angle_rad
        omega = measurement.motor_rate_rad_s
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._pred_a
        b0u, b0w, b1u, b1w, b2u, b2w = self._pred_b
        if (self._t_prev is None or t_s <= self._t_prev
                or elapsed_periods(t_s, self._t_prev, self.period_s) != 1):
            # First sample or a gap: no valid prediction; the electrical pole (~4/period) has
            # brought the current to the held command's.
            self._prediction = None
            self._current_hat = (self._u_prev - self._km * omega) / self._rm
        elif self._prediction is not None and cfg.adaptive and cfg.prediction_gain > 0.0:
            # NLMS on the one-step prediction error of omega (item 3).
            omega_hat, theta_prev = self._prediction
            reg = b1w * theta_prev
            reg_floor = b1w * self._theta_floor
            q = self.q_hat + (cfg.prediction_gain * (omega - omega_hat) * reg
                              / (reg * reg + reg_floor * reg_floor))
            self.q_hat = m.clip(q, self._q_min, self._q_max)
        self._t_prev = t_s

        ref = self.reference.update(t_s, demand_N)
        est = self.estimator
        kd_hat = est.k_drive_from_q(self.q_hat)
        gain = est.motor_angle_per_newton(kd_hat)                      # eq 41
        theta_d, theta_d_rate, theta_d_accel = gain * ref.value, gain * ref.rate, gain * ref.accel
        minus_limit, limit = self._limits(measurement)
        q_hat = self.q_hat
        # Deceleration the supply gives beyond the holding load at the target (item 1).
        r_lim = self._r * limit
        hold = q_hat * theta_d
        decel_up = cfg.braking_margin * m.maximum(r_lim + hold, 0.1 * r_lim)
        decel_down = cfg.braking_margin * m.maximum(r_lim - hold, 0.1 * r_lim)
        f, _ = self._surface(theta_d - theta, decel_up, decel_down, True)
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

        def miss(u: Any, wanted: Any) -> tuple[Any, Any]:
            # Predicted s minus the wanted one, and its derivative in u (> 0: monotone).
            f_next, slope = self._surface(theta_d_next - (theta_free + b0u * u),
                                          decel_up, decel_down, wanted)
            return (omega_free + b1u * u) - rate_next - f_next - s_next, b1u + slope * b0u

        low, _ = miss(minus_limit, True)
        high, _ = miss(limit, True)
        at_low = low >= 0.0
        at_high = m.logical_not(at_low) & (high <= 0.0)
        inside = m.logical_not(at_low | at_high)             # low < 0 < high: a root between
        saturated = (at_low & (low > 0.0)) | (at_high & (high < 0.0))
        lo, hi = minus_limit, limit
        u = m.where(inside, lo + (hi - lo) * low / m.where(inside, low - high, 1.0),
                    m.where(at_low, minus_limit, limit))
        # Safeguarded Newton in the bracket, each scenario until its own miss is below 1e-9.
        active = inside
        for _ in range(40):
            if not m.any(active):
                break
            value, slope = miss(u, active)
            active = active & m.logical_not(abs(value) <= 1e-9)
            above = value > 0.0
            hi = m.where(active & above, u, hi)
            lo = m.where(active & m.logical_not(above), u, lo)
            good = (slope > 0.0) & m.isfinite(slope)
            u_new = m.where(good, u - value / m.where(good, slope, 1.0), lo)
            u_new = m.where((lo < u_new) & (u_new < hi), u_new, 0.5 * (lo + hi))
            u = m.where(active, u_new, u)

        self._u_prev = u
        self._current_hat = a20 * theta + a21 * omega + a22 * i_hat + b2u * u + b2w * load
        self._prediction = (omega_free + b1u * u, m.keep(theta))
        return self._output(u, saturated, kd_hat, theta, s)
