"""Benchmark (not a test): the batched simulator and ``ewb-sim sweep`` against looped single runs,
and the cost of one update of the law itself.

All measured in this run, on this machine, each repeated (min / median / max reported):

* looped: ``ewb_sim.spec.run_spec`` + ``compute_metrics`` one scenario after another (what a
  campaign costs without the batch), on a sample of the scenarios;
* batched: :func:`ewb_sim.batch.simulate_batch` in this process (one core), in chunks of
  ``CHUNK`` scenarios;
* sweep: :func:`ewb_sim.sweep.run_sweep` on an embedded LocalCluster of 2 workers, wall time
  from the first call to ``results.parquet`` and ``summary.json`` written (cluster start-up,
  scheduling, parquet, maps included), each repeat a fresh output directory (nothing resumed);
* law: one ``ReducedSMC.update`` of a single run (N = 1, floats: what the 1 kHz controller node
  pays), replaying the measurements of a 1 s, 30 kN step at mu_p 0.6, for both sliding laws;
  and the same law built for one scenario on arrays of shape (1,), which is what a single run
  would cost if it went through numpy.

Scenarios: 10,000 one-second runs at 1 kHz of the adaptive SMC (modified reference, Taylor
estimator) over mu_p U(0.2, 0.6), eta_p U(0.585, 0.715), 5 / 20 / 30 kN, the paper's plant; and
the same with the realistic actuator of the campaign (1024-count encoder, 9-12 V supply behind
20 mOhm, so the plant takes 8 sub-steps per period); and both with the time-optimal sliding law
(batched only). Written to ``out/bench/batch.json``.

``--quick``: one batched pass of each set and the law's cost only (no looped runs, no sweep),
for alternating two versions of the code on a shared machine; a set the code cannot batch, or
a law on floats only, is reported as such.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import Measurement
from ewb_plant.params import load_params
from ewb_plant.simulator import EWBSimulator
from ewb_sim.batch import BatchUnsupported, simulate_batch
from ewb_sim.metrics import compute_metrics
from ewb_sim.runner import Scenario, constant_demand, simulate
from ewb_sim.spec import RunSpec, run_spec
from ewb_sim.sweep import parse_sweep_spec, run_sweep, scenario_spec

SCENARIOS = 10_000
CHUNK = 1000
LOOPED = 40
REPEATS = 3
OUT = Path('out/bench/batch.json')

PAPER: dict[str, Any] = {
    'scenarios': SCENARIOS, 'seed': 11, 'chunk': CHUNK,
    'base': {'controller': 'asmc', 'reference': 'modified', 'estimator': 'taylor',
             'duration': 1.0, 'rate': 1000},
    'vary': {'mu': {'uniform': [0.2, 0.6]}, 'eta': {'uniform': [0.585, 0.715]},
             'force': {'choice': [5000, 20000, 30000]}},
    'criteria': {'settling_time_s': '<= 0.25', 'overshoot_pct': '<= 1',
                 'mu_error_final': 'abs <= 0.02'},
}
REALISTIC: dict[str, Any] = {
    **PAPER,
    'base': {**PAPER['base'], 'encoder_counts_per_rev': 1024, 'supply_resistance_ohm': 0.02},
    'vary': {**PAPER['vary'], 'supply_emf_V': {'uniform': [9.0, 12.0]}}}


def _time_optimal(doc: dict) -> dict:
    return {**doc, 'base': {**doc['base'], 'sliding_law': 'time-optimal', 'reference': 'step'}}


def _stats(values: list[float]) -> dict[str, float]:
    return {'min': min(values), 'median': statistics.median(values), 'max': max(values)}


def _specs(doc: dict) -> list[RunSpec]:
    sweep = parse_sweep_spec(doc, 'bench')
    cols = sweep.values()
    return [scenario_spec({**sweep.base, **{a.key: cols[a.key][i] for a in sweep.axes}})
            for i in range(sweep.total)]


def _batched(specs: list[RunSpec], repeats: int) -> list[float]:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for start in range(0, len(specs), CHUNK):
            simulate_batch(specs[start:start + CHUNK])
        rates.append(len(specs) / (time.perf_counter() - t0))
    return rates


def measure(name: str, doc: dict, quick: bool = False) -> dict:
    specs = _specs(doc)
    try:
        simulate_batch(specs[:1])
    except BatchUnsupported as exc:
        print(f'{name}: not batched by this code ({exc})')
        return {'scenarios': len(specs), 'batched_one_process_per_s': None, 'why': str(exc)}
    batched = _batched(specs, 1 if quick else REPEATS)
    report: dict[str, Any] = {'scenarios': len(specs), 'scenario_seconds_each': 1.0,
                              'rate_hz': 1000, 'batched_one_process_per_s': _stats(batched)}
    if quick:
        print(f'{name}: batched (1 core) {min(batched):.0f}-{max(batched):.0f} /s')
        return report
    rng = np.random.default_rng(0)
    sample = [specs[i] for i in rng.choice(len(specs), LOOPED, replace=False)]
    looped = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for spec in sample:
            compute_metrics(run_spec(spec))
        looped.append(LOOPED / (time.perf_counter() - t0))
    walls = []
    for _ in range(REPEATS):
        out = Path(tempfile.mkdtemp(prefix='ewb-bench-sweep-'))
        try:
            t0 = time.perf_counter()
            run_sweep(parse_sweep_spec(doc, 'bench'), out, workers=2, say=lambda _: None)
            walls.append(time.perf_counter() - t0)
        finally:
            shutil.rmtree(out, ignore_errors=True)
    swept = [len(specs) / w for w in walls]
    report.update({
        'looped_single_runs_per_s': _stats(looped),
        'sweep_2_workers_per_s': _stats(swept),
        'sweep_2_workers_wall_s': _stats(walls),
        'batched_over_looped': statistics.median(batched) / statistics.median(looped),
        'sweep_over_looped': statistics.median(swept) / statistics.median(looped),
        'looped_wall_s_for_all': len(specs) / statistics.median(looped),
    })
    print(f'{name}: looped {report["looped_single_runs_per_s"]["median"]:.0f} /s, batched '
          f'(1 core) {report["batched_one_process_per_s"]["median"]:.0f} /s '
          f'({report["batched_over_looped"]:.0f}x), sweep on 2 workers '
          f'{report["sweep_2_workers_per_s"]["median"]:.0f} /s '
          f'({report["sweep_over_looped"]:.0f}x): {len(specs)} scenario-seconds in '
          f'{report["sweep_2_workers_wall_s"]["min"]:.1f}-'
          f'{report["sweep_2_workers_wall_s"]["max"]:.1f} s (looped: '
          f'{report["looped_wall_s_for_all"]:.0f} s)')
    return report


def law_cost(sliding_law: str) -> dict:
    """Microseconds per ``update`` of the single-run law (floats), and of the same law built
    for one scenario on (1,) arrays, replaying a recorded run's measurements."""
    params = load_params(None)
    cfg = SMCConfig(sliding_law=sliding_law)
    force = 30000.0
    trace = simulate(EWBSimulator(params, 0.6, 0.65), ReducedSMC(params, cfg, 1e-3),
                     constant_demand(force), Scenario(1.0, 1000.0))
    samples = [(float(a), float(b)) for a, b in zip(trace.motor_angle_rad,
                                                    trace.motor_rate_rad_s)]
    out: dict[str, Any] = {}
    for kind in ('floats', 'arrays_of_one'):
        meas: list[Measurement[Any]]
        demand: Any
        if kind == 'floats':
            meas = [Measurement(a, b) for a, b in samples]
            demand = force
        else:
            meas = [Measurement(np.array([a]), np.array([b])) for a, b in samples]
            demand = np.array([force])
            try:
                ReducedSMC([params], cfg, 1e-3)
            except (TypeError, AttributeError):
                out[f'{kind}_us_per_update'] = None        # a law on floats only
                continue
        per = []
        for _ in range(REPEATS + 2):
            law = ReducedSMC(params if kind == 'floats' else [params], cfg, 1e-3)
            t0 = time.perf_counter()
            for k, m in enumerate(meas):
                law.update(k * 1e-3, m, demand)
            per.append((time.perf_counter() - t0) / len(meas) * 1e6)
        out[f'{kind}_us_per_update'] = _stats(per)
    floats, ones = out['floats_us_per_update'], out['arrays_of_one_us_per_update']
    print(f'law ({sliding_law}): {floats["min"]:.1f}-{floats["max"]:.1f} us per update on '
          'floats' + (f', {ones["min"]:.0f}-{ones["max"]:.0f} us on (1,) arrays' if ones
                      else ''))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true',
                        help='batched rates and the law cost only (no looped runs, no sweep)')
    parser.add_argument('--out', default=str(OUT), help='report JSON [%(default)s]')
    args = parser.parse_args(argv)
    report = {'cores': os.cpu_count(), 'repeats': REPEATS, 'quick': args.quick,
              'load_average_at_start': os.getloadavg(),
              'law_paper': law_cost('paper'),
              'law_time_optimal': law_cost('time-optimal'),
              'paper_plant': measure('paper plant', PAPER, args.quick),
              'realistic_actuator': measure('realistic actuator', REALISTIC, args.quick),
              'paper_plant_time_optimal': measure('paper plant, time-optimal law',
                                                  _time_optimal(PAPER), True),
              'realistic_actuator_time_optimal': measure('realistic actuator, time-optimal law',
                                                         _time_optimal(REALISTIC), True),
              'load_average_at_end': os.getloadavg()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + '\n')
    print(f'written: {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
