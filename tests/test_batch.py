"""The batched simulator equals single ``ewb-sim run``s, and the law over arrays equals the law
on floats, scenario by scenario."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import Measurement
from ewb_controller.factory import make_controller
from ewb_sim.batch import BatchUnsupported, check_batchable, run_metrics, simulate_batch
from ewb_sim.metrics import METRIC_KEYS, TRACE_COLUMNS, compute_metrics
from ewb_sim.runner import constant_demand, simulate
from ewb_sim.spec import RunSpec, run_spec, validate

DURATION = 0.3
TABLES = ([[0.0, 1.5e7], [25000.0, 2.6e7]], [[0.0, 2.0e7], [10000.0, 2.2e7], [40000.0, 3.0e7]])
SAG = [[0.0, 12.0], [0.05, 12.0], [0.08, 9.0], [0.2, 9.0], [0.25, 11.0]]
#: Demand profiles a scenario may play (None: --force from t = 0): re-planned mid-transition,
#: stepped late, modulated, oscillating.
DEMANDS = (None, None, 'step:20000,0.05', 'abs:20000,0.6,10,0.1', 'sine:15000,4000,7',
           'modified:25000,0.1')


def random_scenarios(n: int, seed: int) -> list[RunSpec]:
    """Scenarios with every run option and every actuator effect varied at random, both sliding
    laws, demand profiles, and the design's own caliper stiffness (law and plant) swept."""
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n):
        on = rng.random(13) < 0.5
        fx: dict = {}
        if on[0]:
            fx['encoder_counts_per_rev'] = int(rng.choice([512, 1024, 4096]))
        if on[1]:
            fx['encoder_rate_filter_hz'] = float(rng.uniform(100, 800))
        if on[2]:
            fx['encoder_noise_rad'] = float(rng.uniform(1e-4, 2e-3))
            fx['encoder_noise_seed'] = int(rng.integers(0, 1000))
        if on[3]:
            fx['measurement_delay_periods'] = int(rng.integers(1, 4))
        if on[4]:
            fx['pad_contact'] = True
            if rng.random() < 0.7:
                fx['pad_gap_m'] = float(rng.uniform(0, 5e-5))
        if on[5]:
            fx['caliper_stiffness_table'] = tuple(map(tuple, TABLES[int(rng.integers(0, 2))]))
        if on[6]:
            fx['motor_current_limit_A'] = float(rng.uniform(4, 15))
        if on[7]:
            fx['supply_emf_V'] = float(rng.uniform(9, 12))
        if on[8]:
            fx['supply_resistance_ohm'] = float(rng.uniform(0, 0.05))
            fx.setdefault('supply_emf_V', 12.0)
        if on[9]:
            fx['supply_emf_profile'] = tuple(map(tuple, SAG))
        if on[12]:
            fx['caliper_stiffness_N_m'] = float(rng.uniform(1.6e7, 2.4e7))
        mu = (f'sine:{rng.uniform(0.3, 0.45)!r},0.1,{rng.uniform(0.5, 3)!r}' if on[10]
              else repr(float(rng.uniform(0.2, 0.6))))
        specs.append(validate(RunSpec(
            sliding_law=str(rng.choice(['paper', 'time-optimal'])),
            demand=DEMANDS[int(rng.integers(0, len(DEMANDS)))],
            controller=str(rng.choice(['asmc', 'smc'])),
            reference=str(rng.choice(['step', 'modified'])),
            estimator=str(rng.choice(['taylor', 'exact'])),
            force_N=float(rng.choice([5000.0, 20000.0, 30000.0])), mu_profile=mu,
            eta=float(rng.uniform(0.585, 0.715)), duration_s=DURATION,
            plant_caliper_stiffness_N_m=float(rng.uniform(1.6e7, 2.4e7)) if on[11] else None,
            param_overrides=tuple(sorted(fx.items())))))
    return specs


def trace_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference of two traces' columns, relative to each column's largest value."""
    scale = np.max(np.abs(b), axis=0)
    scale[scale == 0] = 1.0
    return float(np.max(np.abs(a - b) / scale))


def _close(a, b, scale: float, rtol: float = 1e-9) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, bool):
        return a == b
    return abs(a - b) <= rtol * max(abs(b), scale)


#: What "relative" is taken to for each metric (near-zero values are compared to it).
def _scales(spec: RunSpec) -> dict[str, float]:
    return {'settling_time_s': 1.0, 'overshoot_pct': 100.0,
            'steady_state_error_N': spec.force_N, 'max_abs_voltage_V': 12.0,
            'input_energy_J': 1.0, 'mu_true_final': 1.0, 'mu_hat_final': 1.0,
            'mu_error_final': 1.0, 'mu_rms_error': 1.0, 'tracking_rms_error_N': spec.force_N,
            'tracking_peak_error_N': spec.force_N, 'mu_max_abs_error': 1.0}


#: Scenarios in the equality set: 24 already cover every effect, both sliding laws and every
#: demand profile (asserted below).
EQUALITY_SCENARIOS = 24


def test_batch_equals_single_runs_on_random_scenarios_with_every_effect(report):
    specs = random_scenarios(EQUALITY_SCENARIOS, seed=10)
    used = {k for s in specs for k, _ in s.param_overrides}
    assert len(used) == 13               # every effect key appears in the set
    assert {s.sliding_law for s in specs} == {'paper', 'time-optimal'}
    assert {s.demand for s in specs} == set(DEMANDS)
    res = simulate_batch(specs, record=True)
    worst_trace = worst_metric = 0.0
    for spec, metrics, trace in zip(specs, res.metrics, res.traces):
        single = run_spec(spec)
        a, b = trace.columns(), single.columns()
        assert a.shape == b.shape, spec
        diff = trace_gap(a, b)
        worst_trace = max(worst_trace, diff)
        assert diff <= 1e-12, (spec, TRACE_COLUMNS[int(np.argmax(np.max(np.abs(a - b), 0)))])
        for name in ('energy_J', 'sliding_variable'):
            gap = trace_gap(getattr(trace, name)[:, None], getattr(single, name)[:, None])
            worst_trace = max(worst_trace, gap)
            assert gap <= 1e-12, (spec, name, gap)
        ms = compute_metrics(single)
        assert tuple(metrics) == tuple(ms) == METRIC_KEYS
        for key, scale_k in _scales(spec).items():
            assert _close(metrics[key], ms[key], scale_k, 1e-12), (key, metrics[key], ms[key],
                                                                   spec)
            if ms[key] is not None and not isinstance(ms[key], bool):
                worst_metric = max(worst_metric, abs(metrics[key] - ms[key])
                                   / max(abs(ms[key]), scale_k))
        assert metrics['diverged'] == ms['diverged']
    report(f'batch vs {len(specs)} single runs (both sliding laws, demand profiles, every '
           f'effect): trace {worst_trace:.1e}, metrics {worst_metric:.1e} (relative)')


def test_batch_recognises_divergence_like_the_single_run():
    # Self-locking far past the design point (mu_p 0.9, 1.2): the 12 V supply cannot hold it.
    specs = [validate(RunSpec(controller='smc', reference='step', mu_profile='0.9',
                              duration_s=0.5)),
             validate(RunSpec(duration_s=0.5)),
             validate(RunSpec(mu_profile='1.2', duration_s=0.5))]
    res = simulate_batch(specs, record=True)
    for spec, m, tr in zip(specs, res.metrics, res.traces):
        single = run_spec(spec)
        assert m['diverged'] == compute_metrics(single)['diverged']
        assert len(tr.t) == len(single.t)
    assert [m['diverged'] for m in res.metrics] == [True, False, True]
    assert len(res.traces[0].t) < 500 and len(res.traces[1].t) == 500


def test_what_the_batch_does_not_implement_is_refused_by_name():
    for law in ('pi', 'full-smc'):
        with pytest.raises(BatchUnsupported, match=f"controller='{law}': not array-native"):
            check_batchable(RunSpec(controller=law))
    with pytest.raises(BatchUnsupported, match="controller 'lqr': unknown controller"):
        check_batchable(RunSpec(controller='lqr'))
    with pytest.raises(BatchUnsupported, match='voltage_profile'):
        check_batchable(RunSpec(voltage_profile='u.csv'))
    # What used to be refused is batched now.
    check_batchable(RunSpec(demand='sine:20000,5000,2', sliding_law='time-optimal'))


def _moderate_value(f):
    """A value of an SMCConfig field away from its default that keeps the loop smooth (x1.5,
    x0.5 past the range, 5 % of the range from 0; a boundary layer thinned to chattering would
    carry any rounding difference anywhere)."""
    if f.name == 'switching_gain':
        return 48000.0                    # 0.8 r U_max
    if isinstance(f.default, bool):
        return not f.default
    hi = f.metadata.get('range', (0.0, math.inf))[1]
    if f.default == 0.0:
        return 0.05 * hi
    return 1.5 * f.default if 1.5 * f.default <= hi else 0.5 * f.default


@pytest.mark.parametrize('law', ['paper', 'time-optimal'])
def test_the_batch_honours_every_smc_option(law, report):
    """Every SMCConfig field away from its default, one scenario each: batched as the single
    law runs it (the batch steps the law itself, so no option is left unimplemented)."""
    spec = validate(RunSpec(mu_profile='0.55', duration_s=0.25, force_N=20000.0))
    params = spec.params()
    gaps = {}
    for f in dataclasses.fields(SMCConfig):
        if f.name in ('adaptive', 'estimator', 'reference', 'sliding_law'):
            continue                      # chosen by the run's controller and options
        value = _moderate_value(f)
        cfg = dataclasses.replace(SMCConfig(sliding_law=law), **{f.name: value})
        res = simulate_batch([spec], smc=cfg, record=True)
        single = simulate(spec.make_plant(params),
                          make_controller('asmc', params, period_s=1e-3, smc=cfg),
                          constant_demand(spec.force_N), spec.scenario())
        gaps[f.name] = trace_gap(res.traces[0].columns(), single.columns())
        assert gaps[f.name] <= 1e-12, (f.name, value, gaps[f.name])
    assert len(gaps) == len(dataclasses.fields(SMCConfig)) - 4
    worst = max(gaps, key=gaps.__getitem__)
    report(f'batch vs single, {law} law, each of {len(gaps)} SMC options changed: worst '
           f'{gaps[worst]:.1e} ({worst})')
    cfg = SMCConfig(sliding_law=law, pad_mu_max=0.5)
    res = simulate_batch([spec], smc=cfg, record=True)
    assert res.traces[0].mu_hat.max() <= 0.5 + 1e-12     # the projection acts


def test_run_metrics_runs_the_unbatched_singly():
    specs = [validate(RunSpec(controller='pi', duration_s=0.3)),
             validate(RunSpec(duration_s=0.3, mu_profile='0.5'))]
    got = run_metrics(specs)
    for spec, m in zip(specs, got):
        ms = compute_metrics(run_spec(spec))
        for key in METRIC_KEYS:
            assert _close(m[key], ms[key], 1.0), key
    assert math.isfinite(got[0]['input_energy_J'])


# -- the law itself: N scenarios at once equal N laws on floats -----------------------------------
@pytest.mark.parametrize('law, reference, estimator', [
    ('paper', 'modified', 'taylor'), ('paper', 'step', 'exact'),
    ('time-optimal', 'modified', 'exact'), ('time-optimal', 'step', 'taylor')])
def test_the_law_over_arrays_is_the_law_on_floats_scenario_by_scenario(params, law, reference,
                                                                       estimator):
    """Five scenarios with their own design (K_C, supply), measurements and demands - demands
    that change at different times, so each re-plans its own reference - and a hold and a gap
    in the samples shared by all: the (5,) law gives each scenario's float law's numbers
    exactly, though its measurement arrays are refilled in place after each call."""
    designs = [params.replace(caliper_stiffness_N_m=kc, supply_voltage_max_V=u)
               for kc, u in ((2.0e7, 12.0), (1.6e7, 12.0), (2.4e7, 10.0), (2.0e7, 14.0),
                             (1.8e7, 12.0))]
    cfg = SMCConfig(sliding_law=law, reference=reference, estimator=estimator)
    batch = ReducedSMC(designs, cfg, 1e-3)
    singles = [ReducedSMC(p, cfg, 1e-3) for p in designs]
    rng = np.random.default_rng(4)
    demand = np.array([30000.0, 5000.0, 20000.0, 12000.0, 0.0])
    fields = ('voltage_V', 'saturated', 'pad_mu_hat', 'q_hat', 'clamp_force_hat_N',
              'brake_force_hat_N', 'sliding_variable')
    theta = np.zeros(5)
    omega = np.zeros(5)
    changes = saturated = 0
    for k in range(400):
        t = k * 1e-3 if k < 250 else (k + 3) * 1e-3          # a gap of three periods
        change = rng.random(5) < 0.02
        changes += int(change.sum())
        demand = np.where(change, rng.uniform(0.0, 30000.0, 5), demand)
        supply = np.where(rng.random(5) < 0.5, rng.uniform(8.0, 12.0, 5), math.nan)
        if k == 150:
            meas = Measurement(theta, omega, supply_voltage_V=supply)
            held = batch.hold_voltage(meas)
            for j, law_j in enumerate(singles):
                one = Measurement(float(theta[j]), float(omega[j]),
                                  supply_voltage_V=float(supply[j]))
                assert law_j.hold_voltage(one) == held[j]
            continue
        out = batch.update(t, Measurement(theta, omega, supply_voltage_V=supply), demand)
        for j, law_j in enumerate(singles):
            one = law_j.update(t, Measurement(float(theta[j]), float(omega[j]),
                                              supply_voltage_V=float(supply[j])),
                               float(demand[j]))
            assert isinstance(one.voltage_V, float) and isinstance(one.saturated, bool)
            for name in fields:
                assert getattr(out, name)[j] == getattr(one, name), (k, j, name)
        saturated += int(np.sum(out.saturated))
        # A plant-like motion that follows the command, so that the law sees its own effect,
        # written into the same arrays (as the batch's encoder refills its buffer).
        omega[:] = 0.9 * omega + 2.0 * out.voltage_V
        theta += omega * 1e-3
    assert changes >= 20 and saturated > 0
    assert np.array_equal(batch.pad_mu_hat, [s.pad_mu_hat for s in singles])
