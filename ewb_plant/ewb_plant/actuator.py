"""Actuator effects beyond the paper: encoder, pad contact, progressive caliper
stiffness, current limit, supply with internal resistance and sag, measurement delay and noise.

Each effect is a key of the parameter file (:data:`ewb_plant.params.EFFECT_KEYS`), off by
default; with every key off :class:`ewb_plant.simulator.EWBSimulator` is the paper's plant bit
for bit and nothing here runs. Everything here works on N scenarios at once (arrays of shape
``(N,)``, states ``(5, N)``): the single plant uses it with N = 1 and the batched simulator
(:mod:`ewb_sim.batch`) with N scenarios, so there is one implementation of each effect.

Encoder (``encoder_counts_per_rev``, ``encoder_noise_rad``, ``encoder_rate_filter_hz``)
    A real encoder reports whole counts: angle ``floor((theta + noise) / step) * step`` with
    ``step = 2 pi / counts`` (what a quadrature counter holds, counting from the rest position).
    Its rate is what a drive computes from counts: the difference of the reported angle over the
    period just ended, ``(angle_k - angle_(k-1)) / dt`` (0 at the first sample, which has no
    previous count), then, if ``encoder_rate_filter_hz`` > 0, a first-order low-pass
    ``w_f += a (w - w_f)`` with ``a = 1 - exp(-2 pi f_c dt)``. So the law never sees the exact
    rate. The ideal encoder (0 counts, no noise) reports the exact angle and rate (the filter
    still applies to that rate if set). Noise is Gaussian, one draw per sample from numpy's
    PCG64 seeded with ``encoder_noise_seed`` (a reset starts the sequence again).
Measurement delay (``measurement_delay_periods`` = d)
    The reading published at sample k is the one taken at sample k - d (the reading at reset
    before that).
Contact and progressive stiffness (``pad_contact``, ``pad_gap_m``, ``caliper_stiffness_table``)
    The pad compression is ``delta = x_w tan(alpha) - gap``. With contact the pads only push:
    ``F_N = F(max(delta, 0))``; ``F`` is ``K_C delta`` or, with a table of tangent stiffness
    K_C against F_N (linear in F_N between rows), the solution of ``dF/d delta = K_C(F)``:
    exponential within each row interval, ``F = F_j + K_j expm1(s_j (delta - delta_j)) / s_j``.
Power stage (``motor_current_limit_A``, ``supply_emf_V``, ``supply_resistance_ohm``,
``supply_emf_profile``)
    A PWM bridge on a supply of EMF E (sag profile: E(t), taken at the middle of each period)
    behind a resistance R_s. At full duty the supply current is the motor current, so the bridge
    can apply ``-(E + R_s i) <= u <= E - R_s i`` (the bus sags while motoring and rises while
    regenerating). The drive's current loop keeps ``|i| <= I_max`` by lowering the voltage; the
    supply bound wins where both cannot hold (a motor driven by its load). The measured supply
    (what the drive's bus ADC reads, published for the law's saturation) is the bus voltage
    ``U = (E + sqrt(E^2 - 4 R_s u i)) / 2`` from the power balance ``U I_s = u i`` of a lossless
    bridge. With the supply model off the bridge clips at ``+-supply_voltage_max_V``.

Integration with a nonlinear effect on (contact, table, current limit, supply resistance)
    The model stays the exact ZOH of the linear 5-state model (eq 12-13 at the constant
    ``caliper_stiffness_N_m``) over ``plant_substeps`` sub-steps of each period, with two held
    inputs per sub-step: the voltage the power stage applies (set at each sub-step from the
    current at its start: the drive's current loop runs at the sub-step rate) and the wedge
    force that the caliper's nonlinearity adds to the linear model,
    ``r = (mu - tan(alpha)) (F_N(x_w) - K_C tan(alpha) x_w)`` (the A21 term of eq 4), held
    over the sub-step at the mean of its values at the start and at the predicted end (an
    exponential trapezoidal step: predictor with the start value, one corrector). This is
    accurate because that force enters the dynamics only through the small factor
    ``mu - tan(alpha)``: next to the axial stiffness K_A it moves the wedge mode by at most a
    few %, so a held-and-corrected value over 1/8 of a period is close to exact. Measured
    against ``solve_ivp`` (Radau, rtol 1e-10) on random +-12 V sequences with contact lost and
    regained (20 um gap) and with a 1.2e7 -> 3e7 N/m stiffness table, mu_p 0.2 and 0.6:
    largest clamp-force error of the peak force 1.2e-5 with 2 sub-steps, 2.4e-6 with 4 and
    5e-7 to 1.7e-6 with 8 (the default; ``tests/test_realism.py`` reports it); without the
    corrector (first order) 1e-4 to 6e-4 with 2 and 1.2e-5 to 1.5e-4 with 8. The clamp force
    itself is always the exact ``F_N(x_w)``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ewb_plant.discretize import DiscreteStep, zoh_discretize
from ewb_plant.model import full_model

if TYPE_CHECKING:
    from ewb_plant.params import EWBParams

__all__ = ['EffectArrays', 'ActuatorBank', 'PeriodMatrices', 'substep_discretization',
           'caliper_force', 'needs_substeps', 'stack_steps']

_TWO_PI = 2.0 * math.pi
_NOISE_BLOCK = 1024


def needs_substeps(params: 'EWBParams') -> bool:
    """True if the plant is nonlinear within a period (contact, table, current limit, R_s)."""
    supply_on = params.supply_emf_V > 0 or bool(params.supply_emf_profile)
    return bool(params.pad_contact or params.caliper_stiffness_table
                or params.motor_current_limit_A > 0
                or (supply_on and params.supply_resistance_ohm > 0))


def _table_arrays(tables: Sequence[tuple[tuple[float, float], ...]], kc: np.ndarray
                  ) -> tuple[np.ndarray, ...]:
    """Knots (F_j, K_j, slope s_j, delta_j), shape (M, N), of the force-compression curve.

    A scenario without a table gets the one-row table [[0, K_C]]: the linear caliper. Short
    tables are padded with knots at delta = +inf, never reached.
    """
    n = len(tables)
    m = max([len(t) for t in tables] + [1])
    F = np.zeros((m, n))
    K = np.ones((m, n))
    S = np.zeros((m, n))
    D = np.full((m, n), np.inf)
    for j, table in enumerate(tables):
        rows = table if table else ((0.0, float(kc[j])),)
        delta = 0.0
        for i, (f, k) in enumerate(rows):
            F[i, j], K[i, j], D[i, j] = f, k, delta
            if i + 1 < len(rows):
                f1, k1 = rows[i + 1]
                s = (k1 - k) / (f1 - f)
                S[i, j] = s
                delta += math.log(k1 / k) / s if s != 0.0 else (f1 - f) / k
    return F, K, S, D


@dataclasses.dataclass
class EffectArrays:
    """The effect keys of N parameter sets, one array entry per scenario."""

    n: int
    counts: np.ndarray
    angle_step: np.ndarray          #: 2 pi / counts, rad (0: not quantised)
    real_encoder: np.ndarray        #: the rate is differenced from the reported angle
    rate_filter_hz: np.ndarray
    noise_rad: np.ndarray
    noise_seed: np.ndarray
    delay: np.ndarray               #: periods, int
    contact: np.ndarray             #: bool
    gap_m: np.ndarray
    has_table: np.ndarray
    table_F: np.ndarray             #: (M, N) knots of the force-compression curve
    table_K: np.ndarray
    table_S: np.ndarray
    table_D: np.ndarray
    current_limit_A: np.ndarray     #: 0: none
    supply_on: np.ndarray           #: bool
    supply_emf_V: np.ndarray
    supply_resistance_ohm: np.ndarray
    emf_profiles: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  #: (t, emf, scenario idx)
    u_max: np.ndarray               #: supply_voltage_max_V (the clip without a supply model)
    kc: np.ndarray                  #: caliper_stiffness_N_m, N/m (the linear model's)
    kc_tan: np.ndarray              #: K_C tan(alpha), N/m of wedge travel (the linear model)
    tan_alpha: np.ndarray
    substeps: int
    nonlinear_force: bool
    any_current_limit: bool
    any_supply: bool
    any_filter: bool
    any_noise: bool
    any_delay: bool
    any_encoder: bool

    @classmethod
    def from_params(cls, params: Sequence['EWBParams']) -> 'EffectArrays':
        """Effects of N parameter sets; they must share ``plant_substeps``."""
        if not params:
            raise ValueError('no parameter sets')
        sub = {p.plant_substeps for p in params}
        if len(sub) > 1:
            raise ValueError(f'plant_substeps={sorted(sub)}: one value per batch')

        def col(name: str, dtype: type = float) -> np.ndarray:
            return np.array([getattr(p, name) for p in params], dtype=dtype)
        counts = col('encoder_counts_per_rev')
        noise = col('encoder_noise_rad')
        with np.errstate(divide='ignore'):
            step = np.where(counts > 0, _TWO_PI / np.where(counts > 0, counts, 1.0), 0.0)
        kc = col('caliper_stiffness_N_m')
        tan = np.array([p.tan_alpha for p in params])
        F, K, S, D = _table_arrays([p.caliper_stiffness_table for p in params], kc)
        supply_on = np.array([p.supply_emf_V > 0 or bool(p.supply_emf_profile)
                              for p in params])
        groups: dict[tuple[tuple[float, float], ...], list[int]] = {}
        for j, p in enumerate(params):
            if p.supply_emf_profile:
                groups.setdefault(p.supply_emf_profile, []).append(j)
        profiles = [(np.array([r[0] for r in prof]), np.array([r[1] for r in prof]),
                     np.array(idx)) for prof, idx in groups.items()]
        limit = col('motor_current_limit_A')
        rate_filter = col('encoder_rate_filter_hz')
        delay = col('measurement_delay_periods', int)
        contact = col('pad_contact', bool)
        has_table = np.array([bool(p.caliper_stiffness_table) for p in params])
        return cls(
            n=len(params), counts=counts, angle_step=step, real_encoder=(counts > 0) | (noise > 0),
            rate_filter_hz=rate_filter, noise_rad=noise, noise_seed=col('encoder_noise_seed', int),
            delay=delay, contact=contact, gap_m=col('pad_gap_m'), has_table=has_table,
            table_F=F, table_K=K, table_S=S, table_D=D, current_limit_A=limit,
            supply_on=supply_on, supply_emf_V=col('supply_emf_V'),
            supply_resistance_ohm=col('supply_resistance_ohm'), emf_profiles=profiles,
            u_max=col('supply_voltage_max_V'), kc=kc, kc_tan=kc * tan, tan_alpha=tan,
            substeps=int(sub.pop()), nonlinear_force=bool(contact.any() or has_table.any()),
            any_current_limit=bool((limit > 0).any()), any_supply=bool(supply_on.any()),
            any_filter=bool((rate_filter > 0).any()), any_noise=bool((noise > 0).any()),
            any_delay=bool((delay > 0).any()),
            any_encoder=bool(((counts > 0) | (noise > 0) | (rate_filter > 0)).any()))


def caliper_force(x_w: np.ndarray, fx: EffectArrays) -> np.ndarray:
    """Clamp force F_N in N for wedge positions ``x_w`` (m), with contact and stiffness table.

    Scenarios with neither get the paper's ``K_C tan(alpha) x_w`` (eq 5).
    """
    linear = fx.kc_tan * x_w
    if not fx.nonlinear_force:
        return np.asarray(linear)
    delta = fx.tan_alpha * x_w - fx.gap_m
    pushed = np.where(fx.contact, np.maximum(delta, 0.0), delta)
    if fx.has_table.any():
        # Segment j: the last knot with delta_j <= delta (knot 0 at delta = 0).
        j = np.maximum((pushed[None, :] >= fx.table_D).sum(axis=0) - 1, 0)
        cols = np.arange(fx.n)
        f0, k0 = fx.table_F[j, cols], fx.table_K[j, cols]
        s, d0 = fx.table_S[j, cols], fx.table_D[j, cols]
        dd = pushed - d0
        curved = s != 0.0
        s_safe = np.where(curved, s, 1.0)
        with np.errstate(over='ignore', invalid='ignore'):
            table = f0 + np.where(curved, k0 * np.expm1(s_safe * dd) / s_safe, k0 * dd)
        # Below zero compression (no contact model): the spring at its first stiffness.
        table = np.where(pushed < 0.0, fx.table_K[0] * pushed, table)
        force = np.where(fx.has_table, table, fx.kc * pushed)
    else:
        force = fx.kc * pushed
    return np.asarray(np.where(fx.contact | fx.has_table, force, linear))


@dataclasses.dataclass
class PeriodMatrices:
    """Per-scenario ZOH of one (sub-)step in columns: ``x+ = Ad x + Bu u + Br r``.

    ``Ad`` is (5, 5, N); ``Bu``, ``Br`` (5, N) the voltage and wedge-force inputs; ``Aint4``
    (5, N) and ``Bint4`` (2, N) the motor current's integral over the step (for ``int u i dt``).
    """

    Ad: np.ndarray
    Bu: np.ndarray
    Br: np.ndarray
    Aint4: np.ndarray
    Bint4: np.ndarray

    def apply(self, x: np.ndarray, u: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        y = self.Ad[:, 0] * x[0]
        for j in range(1, 5):
            y += self.Ad[:, j] * x[j]
        y += self.Bu * u
        if r is not None:
            y += self.Br * r
        return np.asarray(y)

    def current_integral(self, x: np.ndarray, u: np.ndarray, r: np.ndarray | None
                         ) -> np.ndarray:
        out = self.Aint4[0] * x[0]
        for j in range(1, 5):
            out += self.Aint4[j] * x[j]
        out += self.Bint4[0] * u
        if r is not None:
            out += self.Bint4[1] * r
        return np.asarray(out)

    def free_current(self, x: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        """The motor current at the end of the step with u = 0."""
        out = self.Ad[4, 0] * x[0]
        for j in range(1, 5):
            out += self.Ad[4, j] * x[j]
        if r is not None:
            out += self.Br[4] * r
        return np.asarray(out)


def stack_steps(steps: Sequence[DiscreteStep]) -> PeriodMatrices:
    """Columns of N discretisations (one or two inputs: voltage, then wedge force)."""
    Ad = np.stack([s.Ad for s in steps], axis=-1)
    Bu = np.stack([s.Bd[:, 0] for s in steps], axis=-1)
    two = steps[0].Bd.shape[1] > 1
    Br = np.stack([s.Bd[:, 1] for s in steps], axis=-1) if two else np.zeros_like(Bu)
    Aint4 = np.stack([s.Aint[4] for s in steps], axis=-1)
    Bint4 = np.stack([s.Bint[4, :2] if two else np.array([s.Bint[4, 0], 0.0])
                      for s in steps], axis=-1)
    return PeriodMatrices(Ad, Bu, Br, Aint4, Bint4)


def substep_discretization(params: 'EWBParams', pad_mu: float, screw_efficiency: float,
                           h_s: float) -> DiscreteStep:
    """Exact ZOH over ``h_s`` of the linear model with inputs [voltage, wedge force]."""
    model = full_model(params, pad_mu, screw_efficiency)
    B = np.zeros((5, 2))
    B[:, 0] = model.B[:, 0]
    B[1, 1] = 1.0 / params.wedge_mass_kg       # a force on the wedge (eq 4)
    return zoh_discretize(model.A, B, h_s)


class ActuatorBank:
    """The effects of N scenarios and their state (encoder counts, filter, delay line, noise).

    Parameters
    ----------
    fx : EffectArrays
        The effect keys, per scenario.
    """

    def __init__(self, fx: EffectArrays) -> None:
        self.fx = fx
        self._ring = max(int(fx.delay.max()), 0) + 1
        self.reset(np.zeros((5, fx.n)))

    # -- encoder --------------------------------------------------------------------------------
    def reset(self, x: np.ndarray) -> None:
        """Start again from states ``x`` (5, N): noise sequences, counts, filter, delay line."""
        fx = self.fx
        self._rngs = [np.random.default_rng(int(s)) if fx.noise_rad[j] > 0 else None
                      for j, s in enumerate(fx.noise_seed)]
        self._noise = np.zeros((0, fx.n))
        self._noise_at = 0
        self._angle_prev: np.ndarray | None = None
        self._rate_f = np.zeros(fx.n)
        self._k = 0
        theta, omega = self._encode(x[2], x[3], 0.0)
        self._buf = np.empty((self._ring, 2, fx.n))
        self._buf[:] = np.stack([theta, omega])
        emf = self.emf(0.0)
        self.bus_V = np.where(fx.supply_on, emf, fx.u_max)

    def _next_noise(self) -> np.ndarray:
        if self._noise_at >= len(self._noise):
            block = np.zeros((_NOISE_BLOCK, self.fx.n))
            for j, rng in enumerate(self._rngs):
                if rng is not None:
                    block[:, j] = rng.standard_normal(_NOISE_BLOCK)
            self._noise, self._noise_at = block, 0
        w = self._noise[self._noise_at]
        self._noise_at += 1
        return np.asarray(w)

    def _encode(self, theta: np.ndarray, omega: np.ndarray, dt: float
                ) -> tuple[np.ndarray, np.ndarray]:
        fx = self.fx
        if not fx.any_encoder:
            return theta, omega
        angle = theta
        if fx.any_noise:
            angle = angle + fx.noise_rad * self._next_noise()
        step = fx.angle_step
        quantised = np.where(step > 0, np.floor(angle / np.where(step > 0, step, 1.0)) * step,
                             angle)
        if self._angle_prev is None or dt <= 0:
            diff_rate = np.zeros(fx.n)
        else:
            diff_rate = (quantised - self._angle_prev) / dt
        self._angle_prev = quantised
        rate = np.where(fx.real_encoder, diff_rate, omega)
        if fx.any_filter:
            if dt > 0:
                a = -np.expm1(-_TWO_PI * fx.rate_filter_hz * dt)
                self._rate_f = self._rate_f + a * (rate - self._rate_f)
            else:
                # The first sample: the filter starts on the first rate it sees.
                self._rate_f = rate
            rate = np.where(fx.rate_filter_hz > 0, self._rate_f, rate)
        return np.where(fx.real_encoder, quantised, theta), rate

    def sample(self, x: np.ndarray, dt: float, u_last: np.ndarray, emf: np.ndarray) -> None:
        """Take the readings at the end of a step of ``dt`` s: encoder and supply bus."""
        theta, omega = self._encode(x[2], x[3], dt)
        self._k += 1
        self._buf[self._k % self._ring, 0] = theta
        self._buf[self._k % self._ring, 1] = omega
        if self.fx.any_supply:
            self.bus_V = self.bus_voltage(emf, u_last, x[4])

    @property
    def reading(self) -> tuple[np.ndarray, np.ndarray]:
        """(motor angle rad, motor rate rad/s) the encoder reports now (after the delay)."""
        fx = self.fx
        if not fx.any_delay:
            row = self._buf[self._k % self._ring]
            return row[0], row[1]
        idx = (self._k - fx.delay) % self._ring
        cols = np.arange(fx.n)
        return self._buf[idx, 0, cols], self._buf[idx, 1, cols]

    # -- power stage ----------------------------------------------------------------------------
    def emf(self, t_s: float) -> np.ndarray:
        """Supply EMF E(t) per scenario, V (U_max where there is no supply model)."""
        fx = self.fx
        e = np.where(fx.supply_on, fx.supply_emf_V, fx.u_max)
        if fx.emf_profiles:
            e = e.copy()
            for t, v, idx in fx.emf_profiles:
                e[idx] = np.interp(t_s, t, v)
        return e

    def bus_voltage(self, emf: np.ndarray, u: np.ndarray, current: np.ndarray) -> np.ndarray:
        """Bus voltage from the bridge's power balance (see the module docstring), V."""
        fx = self.fx
        rs = fx.supply_resistance_ohm
        disc = np.maximum(emf * emf - 4.0 * rs * u * current, 0.0)
        return np.where(fx.supply_on, 0.5 * (emf + np.sqrt(disc)), fx.u_max)

    def voltage_bounds(self, emf: np.ndarray, current: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) voltage the bridge can apply at motor current ``current``."""
        fx = self.fx
        if not fx.any_supply:
            return -fx.u_max, fx.u_max
        rs_i = fx.supply_resistance_ohm * current
        hi = np.where(fx.supply_on, np.maximum(emf - rs_i, 0.0), fx.u_max)
        lo = np.where(fx.supply_on, -np.maximum(emf + rs_i, 0.0), -fx.u_max)
        return lo, hi

    # -- one period with a nonlinear effect -------------------------------------------------------
    def integrate_period(self, x: np.ndarray, u_cmd: np.ndarray, sub: PeriodMatrices,
                         pad_mu: np.ndarray, emf: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``plant_substeps`` exact sub-steps (see the module docstring).

        Returns the new state (5, N), the mean applied voltage, ``int u i dt`` over the period
        and the voltage of the last sub-step (for the bus reading).
        """
        fx = self.fx
        n = fx.substeps
        applied = np.zeros(fx.n)
        energy = np.zeros(fx.n)
        u = u_cmd
        limit = fx.current_limit_A
        def drive(x: np.ndarray, r: np.ndarray | None) -> np.ndarray:
            u = u_cmd
            if fx.any_current_limit:
                # The current loop: the voltage that ends the sub-step at the limit, at most.
                free = sub.free_current(x, r)
                u_hi = (limit - free) / sub.Bu[4]
                u_lo = (-limit - free) / sub.Bu[4]
                u = np.where(limit > 0, np.minimum(np.maximum(u, u_lo), u_hi), u)
            return np.asarray(np.minimum(np.maximum(u, lo), hi))

        for _ in range(n):
            lo, hi = self.voltage_bounds(emf, x[4])
            r = None
            if fx.nonlinear_force:
                r = self.wedge_force(x, pad_mu)
                # Trapezoidal correction: the force averaged over the predicted sub-step.
                x_pred = sub.apply(x, drive(x, r), r)
                r = 0.5 * (r + self.wedge_force(x_pred, pad_mu))
            u = drive(x, r)
            energy += u * sub.current_integral(x, u, r)
            x = sub.apply(x, u, r)
            applied += u
        return x, applied / n, energy, u

    def wedge_force(self, x: np.ndarray, pad_mu: np.ndarray) -> np.ndarray:
        """What the caliper's nonlinearity adds to the linear model's wedge force, N (eq 4)."""
        fx = self.fx
        return np.asarray((pad_mu - fx.tan_alpha) * (caliper_force(x[0], fx) - fx.kc_tan * x[0]))
