"""Batched closed-loop simulator: N scenarios of ``ewb-sim run`` stepped at once.

The plant state is an array ``(5, N)``; each scenario has its own exact ZOH matrices (mu_p,
eta_p and K_C,p vary) and its own actuator effects (the arrays of :mod:`ewb_plant.actuator`, the
same code the single plant runs). The law is the run's own law built for N scenarios
(:func:`ewb_controller.factory.make_array_controller`: the adaptive or fixed SMC of
:mod:`ewb_controller.asmc` with either sliding law, estimator and reference, or an array-native
plug-in), the very code a single run steps, so that a batch equals N single runs
(:func:`ewb_sim.spec.run_spec`) to rounding (tested on random scenarios with every effect
varied). Each scenario plays its own demand profile. The metrics are
:func:`ewb_sim.metrics.compute_metrics` of each scenario's rows (kept for the batch while it runs:
7 floats per scenario and period).

What is not batched - a law that is not array-native (``full-smc``, ``pi``, a plug-in without
``array_native = True``), an open-loop voltage profile, a scenario option this module does not
read - is refused with :class:`BatchUnsupported` naming it; :func:`run_metrics` runs such
scenarios one by one instead.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np
from scipy.linalg import expm

from ewb_controller.asmc import SMCConfig
from ewb_controller.base import NEEDS_CLAMP_FORCE, NEEDS_FULL_STATE, Measurement
from ewb_controller.demand_profiles import parse_demand_profile
from ewb_controller.factory import (ControllerError, controller_is_array_native,
                                    make_array_controller)
from ewb_plant.actuator import (ActuatorBank, EffectArrays, PeriodMatrices, caliper_force,
                                needs_substeps)
from ewb_plant.friction import ConstantMu
from ewb_plant.model import full_model
from ewb_plant.params import EWBParams, check_pad_mu
from ewb_sim.metrics import Trace, compute_metrics
from ewb_sim.runner import DIVERGENCE_FACTOR
from ewb_sim.spec import RunSpec, run_spec

__all__ = ['BatchUnsupported', 'BatchResult', 'simulate_batch', 'run_metrics',
           'check_batchable']

#: RunSpec fields the batch reads; another one away from its default is refused.
_SPEC_FIELDS = {'controller', 'reference', 'force_N', 'mu_profile', 'eta', 'estimator',
                'duration_s', 'rate_hz', 'params_path', 'supply_limit_V', 'voltage_profile',
                'param_overrides', 'plant_caliper_stiffness_N_m', 'demand', 'sliding_law'}


class BatchUnsupported(ValueError):
    """A scenario or law option the batch does not implement (the message names it)."""


@dataclasses.dataclass
class BatchResult:
    """Per scenario, in input order: ``metrics`` (the keys of metrics.json) and, when recorded,
    the full ``traces``."""

    metrics: list[dict[str, Any]]
    traces: list[Trace] | None = None


def check_batchable(spec: RunSpec) -> None:
    """Raise :class:`BatchUnsupported` naming what the batch cannot compute for ``spec``."""
    try:
        native = controller_is_array_native(spec.controller)
    except ControllerError as exc:
        raise BatchUnsupported(f'controller {exc}') from None
    if not native:
        raise BatchUnsupported(f'controller={spec.controller!r}: not array-native (the batch '
                               'runs laws that step N scenarios at once: asmc, smc, plug-ins '
                               'with array_native = True); run such scenarios singly')
    if spec.voltage_profile is not None:
        raise BatchUnsupported('voltage_profile: open-loop runs are not batched')
    defaults = RunSpec()
    for f in dataclasses.fields(RunSpec):
        if f.name not in _SPEC_FIELDS and getattr(spec, f.name) != getattr(defaults, f.name):
            raise BatchUnsupported(f'{f.name}={getattr(spec, f.name)!r}: not implemented by '
                                   'the batch (its default is; run such scenarios singly)')


def _law_config(spec: RunSpec, smc: SMCConfig | None) -> SMCConfig:
    """The SMC settings of ``spec``'s run (``smc``, where given, in place of the defaults)."""
    return SMCConfig(sliding_law=spec.sliding_law) if smc is None else smc


def _demand_table(specs: Sequence[RunSpec], steps: int, dt: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Each distinct demand profile on the control grid ``t_k = k dt`` (as the single run
    evaluates it), shape (profiles, steps), and each scenario's row in it."""
    rows: dict[str, int] = {}
    index = np.array([rows.setdefault(s.demand_profile, len(rows)) for s in specs],
                     dtype=np.intp)
    table = np.empty((len(rows), steps))
    for text, i in rows.items():
        demand = parse_demand_profile(text)
        table[i] = [float(demand(k * dt)) for k in range(steps)]
    return table, index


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
    """One batch of scenarios that share law, sliding law, reference, estimator, rate, duration
    and the plant's integration (exact step, or ``plant_substeps`` sub-steps)."""
    first = specs[0]
    n = len(specs)
    scenario = first.scenario()
    dt = scenario.period_s
    steps = scenario.steps
    designs = [cache.design(s) for s in specs]
    plants = [cache.plant(s) for s in specs]
    law = make_array_controller(first.controller, designs, period_s=1.0 / first.rate_hz,
                                estimator=first.estimator, reference=first.reference,
                                smc=_law_config(first, smc))
    needs_force = NEEDS_CLAMP_FORCE in law.needs
    needs_state = NEEDS_FULL_STATE in law.needs
    profiles = [s.friction() for s in specs]
    etas = np.array([float(s.eta) for s in specs])
    demands, demand_row = _demand_table(specs, steps, dt)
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
    supply_model = bank is not None and fx.any_supply
    every_supply = supply_model and bool(fx.supply_on.all())
    # Demands that hold from t = 0 (a --force step) are one array for the whole run.
    steady_demand = demands[demand_row, 0] if bool(np.all(demands == demands[:, :1])) else None
    peak_demand = np.zeros(n) if steady_demand is None else np.abs(steady_demand)
    # The plant's own clock, accumulated period by period as the single plant keeps it (its mu
    # profile and supply EMF are read at mid-period on it); the law's time is k * dt.
    t_plant = 0.0
    for k in range(steps):
        t = k * dt
        if steady_demand is None:
            demand = demands[demand_row, k]
            peak_demand = np.maximum(peak_demand, np.abs(demand))
        else:
            demand = steady_demand
        # -- the plant's outputs at t_k ---------------------------------------------------------
        if bank is not None and fx.nonlinear_force:
            force = caliper_force(x[0], fx)
        else:
            force = fx.kc_tan * x[0]
        # The bank refills its reading in place, and a law may keep what it is given: a copy
        # (x itself is replaced, never written, from one period to the next).
        if bank is not None:
            theta, omega = (v.copy() for v in bank.reading)
        else:
            theta, omega = x[2], x[3]
        # -- the law, reading what the single run's law reads ----------------------------------
        supply: np.ndarray | float = math.nan
        if supply_model:
            assert bank is not None
            supply = bank.bus_V if every_supply else np.where(fx.supply_on, bank.bus_V,
                                                               math.nan)
        out = law.update(t, Measurement(
            theta, omega, clamp_force_N=force if needs_force else math.nan,
            full_state=x.copy() if needs_state else None, supply_voltage_V=supply), demand)
        u_cmd = _per_scenario(out.voltage_V, n, 'voltage_V', first.controller)
        # -- the plant's step over [t_k, t_k+1) -------------------------------------------------
        if var_idx.size and k > 0:
            t_mid = t_plant + 0.5 * dt
            for j in var_idx:
                mu_now[j] = check_pad_mu(plants[j], profiles[j](t_mid), 'pad_mu')
            A, B = _models([plants[j] for j in var_idx], mu_now[var_idx], etas[var_idx],
                           substeps)
            part = _stack_zoh(A, B, h)
            for name in ('Ad', 'Bu', 'Br', 'Aint4', 'Bint4'):
                getattr(mats, name)[..., var_idx] = getattr(part, name)
        x_before = x
        if bank is not None:
            emf = bank.emf(t_plant + 0.5 * dt)
        if substeps:
            assert bank is not None
            x, u_applied, energy, u_last = bank.integrate_period(x, u_cmd, mats, mu_now, emf)
        else:
            bound = np.where(fx.supply_on, emf, fx.u_max) if supply_model else fx.u_max
            u_applied = np.minimum(np.maximum(u_cmd, -bound), bound)
            energy = u_applied * mats.current_integral(x, u_applied, None)
            x = mats.apply(x, u_applied, None)
            u_last = u_applied
        t_plant += dt
        if bank is not None:
            bank.sample(x, dt, u_last, emf)
        rows_done[active] = k + 1
        cols['clamp_force_N'][k] = force
        cols['voltage_V'][k] = u_applied
        cols['energy'][k] = energy
        cols['mu_true'][k] = mu_now
        cols['mu_hat'][k] = out.pad_mu_hat
        if record:
            cols['motor_angle_rad'][k] = x_before[2]
            cols['motor_rate_rad_s'][k] = x_before[3]
            cols['current_A'][k] = x_before[4]
            cols['sliding'][k] = out.sliding_variable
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
        trace = Trace(t=t_all[:m].copy(), demand_N=demands[demand_row[sc], :m].copy(),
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


def _per_scenario(value: Any, n: int, field: str, controller: str) -> np.ndarray:
    """A law's output as (N,) floats; a float broadcasts, another shape is the law's error."""
    out = np.asarray(value, dtype=float)
    if out.shape == (n,):
        return out
    if out.shape == ():
        return np.full(n, float(out))
    raise ValueError(f'controller {controller!r}: update returned {field} of shape {out.shape} '
                     f'for {n} scenarios, expected ({n},)')


def _group_key(spec: RunSpec, cache: _ParamsCache) -> tuple:
    plant = cache.plant(spec)
    return (spec.controller, spec.sliding_law, spec.reference, spec.estimator,
            float(spec.rate_hz), float(spec.duration_s), needs_substeps(plant),
            plant.plant_substeps)


def simulate_batch(specs: Sequence[RunSpec], smc: SMCConfig | None = None,
                   record: bool = False) -> BatchResult:
    """Simulate every scenario of ``specs`` (validated RunSpecs) in batches.

    Scenarios are grouped by law, sliding law, reference, estimator, rate, duration and plant
    integration; each group is stepped as one array. ``smc`` replaces the SMC's settings,
    sliding law included (the controller name still chooses adaptive or fixed; other laws
    ignore it). ``record`` keeps every trace (memory: 9 floats per scenario and period).
    """
    for spec in specs:
        check_batchable(spec)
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

