"""Benchmark (not a test): the batched simulator and ``ewb-sim sweep`` against looped single runs.

All measured in this run, on this machine, each repeated (min / median / max reported):

* looped: ``ewb_sim.spec.run_spec`` + ``compute_metrics`` one scenario after another (what a
  campaign costs without the batch), on a sample of the scenarios;
* batched: :func:`ewb_sim.batch.simulate_batch` in this process (one core), in chunks of
  ``CHUNK`` scenarios;
* sweep: :func:`ewb_sim.sweep.run_sweep` on an embedded LocalCluster of 2 workers, wall time
  from the first call to ``results.parquet`` and ``summary.json`` written (cluster start-up,
  scheduling, parquet, maps included), each repeat a fresh output directory (nothing resumed).

Scenarios: 10,000 one-second runs at 1 kHz of the adaptive SMC (modified reference, Taylor
estimator) over mu_p U(0.2, 0.6), eta_p U(0.585, 0.715), 5 / 20 / 30 kN, the paper's plant; and
the same with the realistic actuator of the campaign (1024-count encoder, 9-12 V supply behind
20 mOhm, so the plant takes 8 sub-steps per period). Written to ``out/bench/batch.json``.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ewb_sim.batch import simulate_batch
from ewb_sim.metrics import compute_metrics
from ewb_sim.spec import RunSpec, run_spec
from ewb_sim.sweep import parse_sweep_spec, run_sweep, scenario_spec

SCENARIOS = 10_000
CHUNK = 1000
LOOPED = 40
REPEATS = 3
OUT = Path('out/bench/batch.json')

PAPER = {
    'scenarios': SCENARIOS, 'seed': 11, 'chunk': CHUNK,
    'base': {'controller': 'asmc', 'reference': 'modified', 'estimator': 'taylor',
             'duration': 1.0, 'rate': 1000},
    'vary': {'mu': {'uniform': [0.2, 0.6]}, 'eta': {'uniform': [0.585, 0.715]},
             'force': {'choice': [5000, 20000, 30000]}},
    'criteria': {'settling_time_s': '<= 0.25', 'overshoot_pct': '<= 1',
                 'mu_error_final': 'abs <= 0.02'},
}
REALISTIC = {**PAPER,
             'base': {**PAPER['base'], 'encoder_counts_per_rev': 1024,
                      'supply_resistance_ohm': 0.02},
             'vary': {**PAPER['vary'], 'supply_emf_V': {'uniform': [9.0, 12.0]}}}


def _stats(values: list[float]) -> dict[str, float]:
    return {'min': min(values), 'median': statistics.median(values), 'max': max(values)}


def _specs(doc: dict) -> list[RunSpec]:
    sweep = parse_sweep_spec(doc, 'bench')
    cols = sweep.values()
    return [scenario_spec({**sweep.base, **{a.key: cols[a.key][i] for a in sweep.axes}})
            for i in range(sweep.total)]


def measure(name: str, doc: dict) -> dict:
    specs = _specs(doc)
    rng = np.random.default_rng(0)
    sample = [specs[i] for i in rng.choice(len(specs), LOOPED, replace=False)]
    looped, batched, swept = [], [], []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for spec in sample:
            compute_metrics(run_spec(spec))
        looped.append(LOOPED / (time.perf_counter() - t0))
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for start in range(0, len(specs), CHUNK):
            simulate_batch(specs[start:start + CHUNK])
        batched.append(len(specs) / (time.perf_counter() - t0))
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
    report = {
        'scenarios': len(specs), 'scenario_seconds_each': 1.0, 'rate_hz': 1000,
        'looped_single_runs_per_s': _stats(looped),
        'batched_one_process_per_s': _stats(batched),
        'sweep_2_workers_per_s': _stats(swept),
        'sweep_2_workers_wall_s': _stats(walls),
        'batched_over_looped': statistics.median(batched) / statistics.median(looped),
        'sweep_over_looped': statistics.median(swept) / statistics.median(looped),
        'looped_wall_s_for_all': len(specs) / statistics.median(looped),
    }
    print(f'{name}: looped {report["looped_single_runs_per_s"]["median"]:.0f} /s, batched '
          f'(1 core) {report["batched_one_process_per_s"]["median"]:.0f} /s '
          f'({report["batched_over_looped"]:.0f}x), sweep on 2 workers '
          f'{report["sweep_2_workers_per_s"]["median"]:.0f} /s '
          f'({report["sweep_over_looped"]:.0f}x): {len(specs)} scenario-seconds in '
          f'{report["sweep_2_workers_wall_s"]["min"]:.1f}-'
          f'{report["sweep_2_workers_wall_s"]["max"]:.1f} s (looped: '
          f'{report["looped_wall_s_for_all"]:.0f} s)')
    return report


def main() -> int:
    report = {'cores': os.cpu_count(), 'repeats': REPEATS,
              'load_average_at_start': os.getloadavg(),
              'paper_plant': measure('paper plant', PAPER),
              'realistic_actuator': measure('realistic actuator', REALISTIC),
              'load_average_at_end': os.getloadavg()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + '\n')
    print(f'written: {OUT}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
