"""The batched simulator equals single ``ewb-sim run``s (issue 10, section 2)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ewb_controller.asmc import SMCConfig
from ewb_sim.batch import (BatchUnsupported, _IMPLEMENTED, check_batchable, run_metrics,
                           simulate_batch)
from ewb_sim.metrics import METRIC_KEYS, TRACE_COLUMNS, compute_metrics
from ewb_sim.spec import RunSpec, run_spec, validate

DURATION = 0.3
TABLES = ([[0.0, 1.5e7], [25000.0, 2.6e7]], [[0.0, 2.0e7], [10000.0, 2.2e7], [40000.0, 3.0e7]])
SAG = [[0.0, 12.0], [0.05, 12.0], [0.08, 9.0], [0.2, 9.0], [0.25, 11.0]]


def random_scenarios(n: int, seed: int) -> list[RunSpec]:
    """Scenarios with every run option and every actuator effect varied at random."""
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n):
        on = rng.random(12) < 0.5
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
        mu = (f'sine:{rng.uniform(0.3, 0.45)!r},0.1,{rng.uniform(0.5, 3)!r}' if on[10]
              else repr(float(rng.uniform(0.2, 0.6))))
        specs.append(validate(RunSpec(
            controller=str(rng.choice(['asmc', 'smc'])),
            reference=str(rng.choice(['step', 'modified'])),
            estimator=str(rng.choice(['taylor', 'exact'])),
            force_N=float(rng.choice([5000.0, 20000.0, 30000.0])), mu_profile=mu,
            eta=float(rng.uniform(0.585, 0.715)), duration_s=DURATION,
            plant_caliper_stiffness_N_m=float(rng.uniform(1.6e7, 2.4e7)) if on[11] else None,
            param_overrides=tuple(sorted(fx.items())))))
    return specs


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


def test_batch_equals_single_runs_on_50_random_scenarios_with_every_effect(report):
    specs = random_scenarios(50, seed=10)
    used = {k for s in specs for k, _ in s.param_overrides}
    assert len(used) == 12               # every effect key appears in the set
    res = simulate_batch(specs, record=True)
    worst_trace = worst_metric = 0.0
    for spec, metrics, trace in zip(specs, res.metrics, res.traces):
        single = run_spec(spec)
        a, b = trace.columns(), single.columns()
        assert a.shape == b.shape, spec
        scale = np.max(np.abs(b), axis=0)
        scale[scale == 0] = 1.0
        diff = np.max(np.abs(a - b) / scale)
        worst_trace = max(worst_trace, float(diff))
        assert diff <= 1e-9, (spec, TRACE_COLUMNS[int(np.argmax(np.max(np.abs(a - b), 0)))])
        np.testing.assert_allclose(trace.energy_J, single.energy_J, rtol=1e-9, atol=1e-12)
        ms = compute_metrics(single)
        assert tuple(metrics) == tuple(ms) == METRIC_KEYS
        for key, scale_k in _scales(spec).items():
            assert _close(metrics[key], ms[key], scale_k), (key, metrics[key], ms[key], spec)
            if ms[key] is not None and not isinstance(ms[key], bool):
                worst_metric = max(worst_metric, abs(metrics[key] - ms[key])
                                   / max(abs(ms[key]), scale_k))
        assert metrics['diverged'] == ms['diverged']
    report(f'batch vs 50 single runs, every effect varied: trace {worst_trace:.1e}, metrics '
           f'{worst_metric:.1e} (relative)')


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
    with pytest.raises(BatchUnsupported, match="controller='pi'"):
        check_batchable(RunSpec(controller='pi'))
    with pytest.raises(BatchUnsupported, match='voltage_profile'):
        check_batchable(RunSpec(voltage_profile='u.csv'))
    extra = [f for f in dataclasses.fields(SMCConfig) if f.name not in _IMPLEMENTED]
    for f in extra:
        for value in _other_values(f):
            cfg = dataclasses.replace(SMCConfig(), **{f.name: value})
            with pytest.raises(BatchUnsupported, match=f'SMCConfig.{f.name}='):
                check_batchable(RunSpec(), cfg)
    for f in dataclasses.fields(RunSpec):
        if f.name == 'demand':
            with pytest.raises(BatchUnsupported, match='demand='):
                check_batchable(RunSpec(demand='sine:20000,5000,2'))


def _other_values(f):
    choices = f.metadata.get('choices')
    if choices:
        return [c for c in choices if c != f.default][:1]
    if isinstance(f.default, bool):
        return [not f.default]
    if isinstance(f.default, (int, float)):
        lo, hi = f.metadata.get('range', (0.0, 2 * f.default + 1))
        return [0.5 * (f.default + hi)] if 0.5 * (f.default + hi) != f.default else []
    return []


def test_batched_law_honours_gains_it_implements():
    cfg = SMCConfig(lambda_per_s=50.0, boundary_layer_ratio=200.0, adaptation_gain=4.0,
                    normalised_adaptation=False, pad_mu_max=0.5)
    spec = validate(RunSpec(mu_profile='0.55', duration_s=0.3, force_N=20000.0))
    res = simulate_batch([spec], smc=cfg, record=True)
    from ewb_controller.factory import make_controller
    from ewb_sim.runner import constant_demand, simulate
    params = spec.params()
    law = make_controller('asmc', params, period_s=1e-3, smc=cfg)
    single = simulate(spec.make_plant(params), law, constant_demand(spec.force_N),
                      spec.scenario())
    np.testing.assert_allclose(res.traces[0].columns(), single.columns(), rtol=1e-9,
                               atol=1e-9)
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
