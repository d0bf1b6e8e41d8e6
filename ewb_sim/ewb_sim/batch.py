"""Batched closed-loop simulator: N scenarios of ``ewb-sim run`` stepped at once.

The state is an array ``(5, N)``; each scenario has its own exact ZOH matrices (mu_p, eta_p and
K_C,p vary), its own law constants, and its own actuator effects (the arrays of
:mod:`ewb_plant.actuator`, the same code the single plant runs). The law is the adaptive or
fixed SMC of :mod:`ewb_controller.asmc` (eq 45, 50, 68-69) with its estimators and references,
written over arrays here, operation for operation as the single law computes it, so that a
batch equals N single runs (:func:`ewb_sim.spec.run_spec`) to rounding (tested on random
scenarios with every effect varied). The metrics are :func:`ewb_sim.metrics.compute_metrics`
of each scenario's rows (kept for the batch while it runs: 7 floats per scenario and period).

What is batched: ``asmc`` and ``smc`` with either estimator and reference, a constant demand,
any mu profile (a time-varying one costs one matrix exponential per scenario and period, as
in the single run), every actuator effect. Anything else (another law, an open-loop voltage
profile, a demand profile, an :class:`~ewb_controller.asmc.SMCConfig` option this module does
not implement) is refused with :class:`BatchUnsupported` naming it; :func:`run_metrics` runs
such scenarios one by one instead.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np
from scipy.linalg import expm

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_plant.actuator import (ActuatorBank, EffectArrays, PeriodMatrices, caliper_force,
                                needs_substeps)
from ewb_plant.friction import ConstantMu
from ewb_plant.model import full_model
from ewb_plant.params import EWBParams, check_pad_mu
from ewb_sim.metrics import Trace, compute_metrics
from ewb_sim.runner import DIVERGENCE_FACTOR
from ewb_sim.spec import RunSpec, run_spec

__all__ = ['BatchUnsupported', 'BatchResult', 'simulate_batch', 'run_metrics',
           'BATCH_CONTROLLERS', 'check_batchable']

#: Laws the batch implements.
BATCH_CONTROLLERS = ('asmc', 'smc')
#: SMCConfig fields the batched law implements (any other must stay at its default).
_IMPLEMENTED = {'lambda_per_s', 'switching_gain', 'boundary_layer_ratio', 'adaptation_gain',
                'normalised_adaptation', 'adaptation_reference_force_N',
                'adaptation_floor_force_N', 'adaptive', 'estimator', 'reference', 'rise_time_s',
                'pad_mu_min', 'pad_mu_max'}
#: RunSpec fields the batch reads; another one away from its default is refused.
_SPEC_FIELDS = {'controller', 'reference', 'force_N', 'mu_profile', 'eta', 'estimator',
                'duration_s', 'rate_hz', 'params_path', 'supply_limit_V', 'voltage_profile',
                'param_overrides', 'plant_caliper_stiffness_N_m'}


class BatchUnsupported(ValueError):
    """A scenario or law option the batch does not implement (the message names it)."""


@dataclasses.dataclass
class BatchResult:
    """Per scenario, in input order: ``metrics`` (the keys of metrics.json) and, when recorded,
    the full ``traces``."""

    metrics: list[dict[str, Any]]
    traces: list[Trace] | None = None


def check_batchable(spec: RunSpec, smc: SMCConfig | None = None) -> None:
    """Raise :class:`BatchUnsupported` naming what the batch cannot compute for ``spec``."""
    if spec.controller not in BATCH_CONTROLLERS:
        raise BatchUnsupported(f'controller={spec.controller!r}: the batch runs '
                               f'{", ".join(BATCH_CONTROLLERS)}')
    if spec.voltage_profile is not None:
        raise BatchUnsupported('voltage_profile: open-loop runs are not batched')
    defaults = RunSpec()
    for f in dataclasses.fields(RunSpec):
        if f.name not in _SPEC_FIELDS and getattr(spec, f.name) != getattr(defaults, f.name):
            raise BatchUnsupported(f'{f.name}={getattr(spec, f.name)!r}: not implemented by '
                                   'the batch (its default is; run such scenarios singly)')
    cfg = SMCConfig() if smc is None else smc
    base = SMCConfig()
    for f in dataclasses.fields(SMCConfig):
        if f.name not in _IMPLEMENTED and getattr(cfg, f.name) != getattr(base, f.name):
            raise BatchUnsupported(f'SMCConfig.{f.name}={getattr(cfg, f.name)!r}: not '
                                   'implemented by the batched law (only its default is)')


def _law_config(spec: RunSpec, smc: SMCConfig | None) -> SMCConfig:
    base = SMCConfig() if smc is None else smc
    return dataclasses.replace(base, adaptive=spec.controller == 'asmc',
                               estimator=spec.estimator, reference=spec.reference)


def _stack_zoh(A: np.ndarray, B: np.ndarray, dt: float) -> PeriodMatrices:
    """Exact ZOH of N models at once (``A`` (N, 5, 5), ``B`` (N, 5, m)), as
    :func:`ewb_plant.discretize.zoh_discretize` computes each (the same block exponential)."""
    nsc, n, _ = A.shape
    m = B.shape[2]
    M = np.zeros((nsc, 2 * n + m, 2 * n + m))
    M[:, :n, :n] = A
    M[:, :n, 2 * n:] = B
    M[:, n:2 * n, :n] = np.eye(n)
    E = expm(M * dt)
    Ad = np.ascontiguousarray(E[:, :n, :n].transpose(1, 2, 0))
    Bd = E[:, :n, 2 * n:]
    Bu = np.ascontiguousarray(Bd[:, :, 0].T)
    Br = np.ascontiguousarray(Bd[:, :, 1].T) if m > 1 else np.zeros_like(Bu)
    Aint4 = np.ascontiguousarray(E[:, 2 * n - 1, :n].T)
    bint = E[:, 2 * n - 1, 2 * n:]
    Bint4 = np.stack([bint[:, 0], bint[:, 1] if m > 1 else np.zeros(nsc)])
    return PeriodMatrices(Ad, Bu, Br, Aint4, Bint4)


def _models(plants: Sequence[EWBParams], mus: Sequence[float] | np.ndarray,
            etas: Sequence[float] | np.ndarray, wedge_input: bool
            ) -> tuple[np.ndarray, np.ndarray]:
    A = np.empty((len(plants), 5, 5))
    B = np.zeros((len(plants), 5, 2 if wedge_input else 1))
    for j, (p, mu, eta) in enumerate(zip(plants, mus, etas)):
        model = full_model(p, float(mu), float(eta))
        A[j] = model.A
        B[j, :, 0] = model.B[:, 0]
        if wedge_input:
            B[j, 1, 1] = 1.0 / p.wedge_mass_kg
    return A, B


@dataclasses.dataclass
class _Law:
    """Constants of N reduced-model SMCs (one per scenario), as the single law has them."""

    adaptive: bool
    normalised: bool
    modified: bool
    taylor: bool
    period: float
    rise: float
    lam: float
    eps: float
    p: np.ndarray
    r: np.ndarray
    k: np.ndarray
    phi: np.ndarray
    u_max: np.ndarray
    q0: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    theta_norm: np.ndarray
    theta_floor: np.ndarray
    ell: np.ndarray
    kd0: np.ndarray
    f0: np.ndarray
    df0: np.ndarray
    ka: np.ndarray
    kc_tan: np.ndarray
    tan: np.ndarray
    gain_den: np.ndarray

    @classmethod
    def build(cls, designs: Sequence[EWBParams], cfg: SMCConfig, period: float) -> '_Law':
        laws: dict[EWBParams, ReducedSMC] = {}
        rows = []
        for p in designs:
            law = laws.get(p)
            if law is None:
                law = laws[p] = ReducedSMC(p, cfg, period)
            est = law.estimator
            kd0, ka = est.k_drive_origin, p.axial_stiffness_N_m
            rows.append((
                law._coeffs.p, law._coeffs.r, law.k, law.phi, law.u_max, est.q_origin,
                law._q_min, law._q_max, law._theta_norm, law._theta_floor, est.ell, kd0,
                kd0 * ka / (kd0 + ka), ka ** 2 / (kd0 + ka) ** 2, ka,
                p.caliper_stiffness_N_m * p.tan_alpha, p.tan_alpha,
                p.screw_lead_m * p.caliper_stiffness_N_m * p.tan_alpha))
        a = np.array(rows, dtype=float).T
        return cls(cfg.adaptive, cfg.normalised_adaptation, cfg.reference == 'modified',
                   cfg.estimator == 'taylor', float(period), cfg.rise_time_s,
                   cfg.lambda_per_s, cfg.adaptation_gain, *a)

    def k_drive(self, q: np.ndarray) -> np.ndarray:
        """K_D-hat from q-hat: eq 58 (Taylor) or the exact inversion of eq 52-54."""
        if self.taylor:
            return self.kd0 + (q / self.ell - self.f0) / self.df0
        y = q / self.ell
        with np.errstate(divide='ignore', invalid='ignore'):
            return np.where(y >= self.ka, np.inf, y * self.ka / (self.ka - y))

    def gain(self, kd: np.ndarray) -> np.ndarray:
        """eq 41 per newton (motor_angle_for_clamp_force at 1 N), in the single law's order."""
        return 1.0 * (kd + self.ka) / self.ka * 2.0 * math.pi / self.gain_den


class _ParamsCache:
    """Design and plant parameters of many specs, each file read and each set built once."""

    def __init__(self) -> None:
        self._files: dict[str | None, EWBParams] = {}
        self._designs: dict[tuple, EWBParams] = {}
        self._plants: dict[tuple, EWBParams] = {}

    def design(self, spec: RunSpec) -> EWBParams:
        key = (spec.params_path, spec.supply_limit_V, spec.param_overrides)
        p = self._designs.get(key)
        if p is None:
            base = self._files.get(spec.params_path)
            if base is None:
                base = self._files[spec.params_path] = RunSpec(
                    params_path=spec.params_path).params()
            p = base
            if spec.supply_limit_V is not None:
                p = p.replace(supply_voltage_max_V=spec.supply_limit_V)
            if spec.param_overrides:
                p = p.replace(**dict(spec.param_overrides))
            self._designs[key] = p
        return p

    def plant(self, spec: RunSpec) -> EWBParams:
        key = (spec.params_path, spec.supply_limit_V, spec.param_overrides,
               spec.plant_caliper_stiffness_N_m)
        p = self._plants.get(key)
        if p is None:
            p = self._plants[key] = spec.plant_params(self.design(spec))
        return p


def _run_group(specs: Sequence[RunSpec], smc: SMCConfig | None, record: bool,
               cache: _ParamsCache) -> tuple[list[dict[str, Any]], list[Trace] | None]:
    """One batch of scenarios that share law, reference, estimator, rate, duration and the
    plant's integration (exact step, or ``plant_substeps`` sub-steps)."""
    first = specs[0]
    n = len(specs)
    scenario = first.scenario()
    dt = scenario.period_s
    steps = scenario.steps
    cfg = _law_config(first, smc)
    designs = [cache.design(s) for s in specs]
    plants = [cache.plant(s) for s in specs]
    law = _Law.build(designs, cfg, 1.0 / first.rate_hz)
    profiles = [s.friction() for s in specs]
    etas = np.array([float(s.eta) for s in specs])
    demand = np.array([float(s.force_N) for s in specs])
    varying = np.array([not isinstance(pr, ConstantMu) for pr in profiles])
    var_idx = np.flatnonzero(varying)
    substeps = needs_substeps(plants[0])
    fx = EffectArrays.from_params(plants)
    with_effects = any(p.effects_on for p in plants)
    bank = ActuatorBank(fx) if with_effects else None
    h = dt / fx.substeps if substeps else dt
    mu_now = np.array([check_pad_mu(p, pr(0.5 * dt), 'pad_mu')
                       for p, pr in zip(plants, profiles)])
    A, B = _models(plants, mu_now, etas, substeps)
    mats = _stack_zoh(A, B, h)

    x = np.zeros((5, n))
    if bank is not None:
        bank.reset(x)
    active = np.ones(n, dtype=bool)
    rows_done = np.zeros(n, dtype=int)
    diverged = np.zeros(n, dtype=bool)
    # Per period and scenario: the trace columns the metrics read (and, recorded, the rest).
    cols = {name: np.empty((steps, n)) for name in (
        'clamp_force_N', 'voltage_V', 'energy', 'mu_true', 'mu_hat')}
    if record:
        cols.update({name: np.empty((steps, n)) for name in (
            'motor_angle_rad', 'motor_rate_rad_s', 'current_A', 'sliding')})
    q_hat = law.q0.copy()
    rate_prev = np.zeros(n)
    # The modified reference: one quintic from rest to the demand over rise_time (planned at
    # t = 0, as ModifiedReference plans it on its first update).
    T = law.rise
    c3 = (20 * demand - (12 * 0.0 + 3 * 0.0 * T) * T) / (2 * T ** 3)
    c4 = (-30 * demand + (16 * 0.0 + 3 * 0.0 * T) * T) / (2 * T ** 4)
    c5 = (12 * demand - (6 * 0.0 + 0.0 * T) * T) / (2 * T ** 5)
    c0 = c1 = c2 = 0.0
    peak_demand = np.zeros(n)
    supply_model = bank is not None and fx.any_supply
    lam = law.lam
    for k in range(steps):
        t = k * dt
        peak_demand = np.maximum(peak_demand, np.abs(demand))
        # -- the plant's outputs at t_k ---------------------------------------------------------
        if bank is not None and fx.nonlinear_force:
            force = caliper_force(x[0], fx)
        else:
            force = fx.kc_tan * x[0]
        if bank is not None:
            theta, omega = bank.reading
        else:
            theta, omega = x[2], x[3]
        # -- the law (ReducedSMC.update, eq 50, 68, 69) -----------------------------------------
        if k > 0 and law.adaptive:
            q_hat = np.minimum(np.maximum(q_hat + law.period * rate_prev, law.q_min), law.q_max)
        if law.modified:
            tau = min(max(t - 0.0, 0.0), T)
            value = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
            if t - 0.0 >= T:
                rate = accel = np.zeros(n)
            else:
                rate = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
                accel = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
        else:
            value, rate, accel = demand, np.zeros(n), np.zeros(n)
        kd_hat = law.k_drive(q_hat)
        gain = law.gain(kd_hat)
        theta_d, theta_d_rate, theta_d_accel = gain * value, gain * rate, gain * accel
        s = (omega - theta_d_rate) + lam * (theta - theta_d)
        switching = np.minimum(np.maximum(s / law.phi, -1.0), 1.0)
        u_raw = ((law.p - lam) * omega + q_hat * theta - law.k * switching
                 + theta_d_accel + lam * theta_d_rate) / law.r
        if supply_model:
            assert bank is not None
            v = bank.bus_V
            ok = np.isfinite(v) & (v > 0.0) & fx.supply_on
            limit = np.where(ok, np.minimum(v, law.u_max), law.u_max)
        else:
            limit = law.u_max
        u_cmd = np.minimum(np.maximum(u_raw, -limit), limit)
        saturated = np.abs(u_raw) > limit
        if law.adaptive:
            eps = law.eps
            if law.normalised:
                eps = eps * (law.theta_norm / np.maximum(np.abs(theta_d), law.theta_floor)) ** 2
            rate_prev = np.where(saturated, 0.0, -eps * s * theta)
        mu_hat = law.tan - law.k_drive(q_hat) / law.kc_tan
        # -- the plant's step over [t_k, t_k+1) -------------------------------------------------
        if var_idx.size and k > 0:
            t_mid = t + 0.5 * dt
            for j in var_idx:
                mu_now[j] = check_pad_mu(plants[j], profiles[j](t_mid), 'pad_mu')
            A, B = _models([plants[j] for j in var_idx], mu_now[var_idx], etas[var_idx],
                           substeps)
            part = _stack_zoh(A, B, h)
            for name in ('Ad', 'Bu', 'Br', 'Aint4', 'Bint4'):
                getattr(mats, name)[..., var_idx] = getattr(part, name)
        x_before = x
        if bank is not None:
            emf = bank.emf(t + 0.5 * dt)
        if substeps:
            assert bank is not None
            x, u_applied, energy, u_last = bank.integrate_period(x, u_cmd, mats, mu_now, emf)
        else:
            bound = np.where(fx.supply_on, emf, fx.u_max) if supply_model else fx.u_max
            u_applied = np.minimum(np.maximum(u_cmd, -bound), bound)
            energy = u_applied * mats.current_integral(x, u_applied, None)
            x = mats.apply(x, u_applied, None)
            u_last = u_applied
        if bank is not None:
            bank.sample(x, dt, u_last, emf)
        rows_done[active] = k + 1
        cols['clamp_force_N'][k] = force
        cols['voltage_V'][k] = u_applied
        cols['energy'][k] = energy
        cols['mu_true'][k] = mu_now
        cols['mu_hat'][k] = mu_hat
        if record:
            cols['motor_angle_rad'][k] = x_before[2]
            cols['motor_rate_rad_s'][k] = x_before[3]
            cols['current_A'][k] = x_before[4]
            cols['sliding'][k] = s
        # -- divergence (the single run stops there) --------------------------------------------
        force_after = caliper_force(x[0], fx) if (bank is not None and fx.nonlinear_force) \
            else fx.kc_tan * x[0]
        limit_f = DIVERGENCE_FACTOR * peak_demand
        with np.errstate(invalid='ignore'):
            bad = active & (~np.all(np.isfinite(x), axis=0)
                            | ((limit_f > 0) & (np.abs(force_after) > limit_f)))
        if bad.any():
            diverged |= bad
            active &= ~bad
            # Park the finished scenarios at rest so that they cannot overflow later steps.
            x = np.where(active, x, 0.0)
            if not active.any():
                break
    t_all = np.arange(steps) * dt
    metrics, traces = [], []
    for sc in range(n):
        m = int(rows_done[sc])
        zeros = np.zeros(m)

        def column(name: str, sc: int = sc, m: int = m) -> np.ndarray:
            return cols[name][:m, sc].copy() if name in cols else zeros
        trace = Trace(t=t_all[:m].copy(), demand_N=np.full(m, demand[sc]),
                      clamp_force_N=column('clamp_force_N'), voltage_V=column('voltage_V'),
                      motor_angle_rad=column('motor_angle_rad'),
                      motor_rate_rad_s=column('motor_rate_rad_s'),
                      current_A=column('current_A'), mu_true=column('mu_true'),
                      mu_hat=column('mu_hat'), energy_J=column('energy'),
                      diverged=bool(diverged[sc]),
                      sliding_variable=column('sliding') if record else None)
        metrics.append(compute_metrics(trace))
        if record:
            traces.append(trace)
    return metrics, (traces if record else None)


def _group_key(spec: RunSpec, cache: _ParamsCache) -> tuple:
    plant = cache.plant(spec)
    return (spec.controller, spec.reference, spec.estimator, float(spec.rate_hz),
            float(spec.duration_s), needs_substeps(plant), plant.plant_substeps)


def simulate_batch(specs: Sequence[RunSpec], smc: SMCConfig | None = None,
                   record: bool = False) -> BatchResult:
    """Simulate every scenario of ``specs`` (validated RunSpecs) in batches.

    Scenarios are grouped by law, reference, estimator, rate, duration and plant integration;
    each group is stepped as one array. ``smc`` overrides the law's gains (the controller
    name still chooses adaptive or fixed). ``record`` keeps every trace (memory: 9 floats per
    scenario and period).
    """
    for spec in specs:
        check_batchable(spec, smc)
    cache = _ParamsCache()
    groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(specs):
        groups.setdefault(_group_key(spec, cache), []).append(i)
    metrics: list[dict[str, Any] | None] = [None] * len(specs)
    traces: list[Trace | None] | None = [None] * len(specs) if record else None
    for idx in groups.values():
        m, tr = _run_group([specs[i] for i in idx], smc, record, cache)
        for j, i in enumerate(idx):
            metrics[i] = m[j]
            if traces is not None and tr is not None:
                traces[i] = tr[j]
    return BatchResult([m for m in metrics if m is not None],  # every slot is filled
                       None if traces is None else [t for t in traces if t is not None])


def run_metrics(specs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """metrics.json of each scenario: batched where the batch implements it, else one by one
    (``ewb_sim.spec.run_spec``), with the laws' default gains either way."""
    batchable, single = [], []
    for i, spec in enumerate(specs):
        try:
            check_batchable(spec)
            batchable.append(i)
        except BatchUnsupported:
            single.append(i)
    out: list[dict[str, Any] | None] = [None] * len(specs)
    if batchable:
        res = simulate_batch([specs[i] for i in batchable])
        for i, m in zip(batchable, res.metrics):
            out[i] = m
    for i in single:
        out[i] = compute_metrics(run_spec(specs[i]))
    assert all(m is not None for m in out)
    return [m for m in out if m is not None]

