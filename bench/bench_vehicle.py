"""Benchmark (not a test): the car through ROS in lockstep against the four-plant baseline, the
same stop, runs alternated. Written to ``out/bench/vehicle.json``.

Rows, each repeated ``--repeat`` times (>= 3), in turn:

vehicle
    ``ewb-bringup --vehicle`` (the vehicle node with the four corner plants, the ABS node, four
    controller nodes, the recorder with what the outputs need): simulated seconds per wall
    second of the run (the vehicle's ``run_wall_s``, start to the car at rest).
vehicle, everything recorded
    The same with ``--record-all`` (the encoders, commands and estimates too).
four plants (baseline)
    ``ewb-bringup --corners fl,fr,rl,rr`` for as long as the stop lasts, each corner with the
    vehicle's pad friction and screw efficiency and the pedal's front demand: four plant
    nodes, four controllers, four demand players, the clock authority and the recorder.

The simulated time is the stop's own (``ewb-sim vehicle`` with the same options, which the
lockstep run equals step for step), so every row simulates the same seconds.

Each row also gives the CPU milliseconds per simulated period of the launcher and every node
it started (their rusage once reaped, start-up and the outputs included): lockstep is CPU-bound
on this two-core machine, so the sum says what a run costs whatever else runs meanwhile. The
machine is shared: ``load_1min`` is the load average before each run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BIN = Path(sys.executable).parent
OUT = Path('out/bench/vehicle.json')
#: The stop (the docs' dry row): 100 km/h on dry asphalt, rule-based ABS, no drag.
STOP = ['--surface', 'dry_asphalt', '--abs', 'rule', '--no-aero', '--no-rolling']


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of every waited-for descendant so far: ``ewb-bringup`` waits
    for each node it started, so a run's delta is the launcher's and all its nodes' CPU."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run(args: list[str]) -> dict:
    """One ``ewb-bringup`` run: its timing.json, the CPU of the launcher and its nodes."""
    load = os.getloadavg()[0]
    cpu0 = _children_cpu_s()
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.run([str(BIN / 'ewb-bringup'), *args, '--out', f'{out}/run'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              timeout=1800)
        timing = json.loads((Path(out) / 'run' / 'timing.json').read_text()) \
            if proc.returncode == 0 else {}
    res: dict = {'exit_code': proc.returncode, 'load_1min': round(load, 2), 'timing': timing,
                 'cpu_s': round(_children_cpu_s() - cpu0, 3)}
    if proc.returncode != 0:
        res['stderr'] = proc.stderr[-1500:]
    return res


def stop_duration_s() -> float:
    """The stop's simulated duration, s (offline: the same periods as the lockstep run)."""
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([str(BIN / 'ewb-sim'), 'vehicle', *STOP, '--out', out, '--no-plot'],
                       check=True, stdout=subprocess.DEVNULL)
        return float(json.loads((Path(out) / 'metrics.json').read_text())['stopping_time_s'])


def vehicle(record_all: bool, duration_s: float) -> dict:
    res = run(['--vehicle', *STOP, *(['--record-all'] if record_all else [])])
    t = res['timing']
    wall = t.get('run_wall_s', float('inf'))
    res['sim_s_per_wall_s'] = duration_s / wall if wall > 0 else float('nan')
    res['periods'] = round(duration_s * 1000) + 1
    return res


def baseline(spec: Any, duration_s: float) -> dict:
    from ewb_vehicle.params import CORNERS
    mu = ','.join(f'{c}={m!r}' for c, m in zip(CORNERS, spec.pad_mu))
    eta = ','.join(f'{c}={e!r}' for c, e in zip(CORNERS, spec.screw_efficiency))
    res = run(['--mode', 'lockstep', '--corners', ','.join(CORNERS), '--mu', mu, '--eta', eta,
               '--demand', spec.pedal, '--duration', repr(duration_s)])
    walls = [c.get('run_wall_s', float('inf')) for c in res['timing'].values()] \
        if res['timing'] else [float('inf')]
    res['sim_s_per_wall_s'] = duration_s / max(walls)
    res['periods'] = round(duration_s * 1000) + 1
    return res


def summary(runs: list[dict]) -> dict:
    rtf = [r['sim_s_per_wall_s'] for r in runs]
    cpu = [1e3 * r['cpu_s'] / max(r['periods'], 1) for r in runs]
    return {'sim_s_per_wall_s': {'min': round(min(rtf), 3), 'median':
                                 round(statistics.median(rtf), 3), 'max': round(max(rtf), 3)},
            'cpu_ms_per_period': {'min': round(min(cpu), 3), 'max': round(max(cpu), 3)},
            'runs': runs}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=3, help='runs of each row (>= 3)')
    args = parser.parse_args()
    if args.repeat < 3:
        parser.error(f'--repeat={args.repeat}: at least 3 runs of each row')
    from ewb_vehicle.spec import spec_from_options
    spec = spec_from_options({'surface': 'dry_asphalt', 'abs': 'rule', 'aero': False,
                              'rolling': False})
    rows: dict[str, list[dict]] = {'vehicle': [], 'vehicle_record_all': [],
                                   'four_plants_baseline': []}
    duration = stop_duration_s()
    for i in range(args.repeat):
        rows['vehicle'].append(vehicle(False, duration))
        rows['vehicle_record_all'].append(vehicle(True, duration))
        rows['four_plants_baseline'].append(baseline(spec, duration))
        print(f'run {i + 1}/{args.repeat}: ' + ', '.join(
            f'{k} {r[-1]["sim_s_per_wall_s"]:.2f}x' for k, r in rows.items()), flush=True)
    report = {'date': time.strftime('%Y-%m-%d', time.gmtime()), 'stop': ' '.join(STOP),
              'cpus': os.cpu_count(),
              'simulated_s': duration, 'repeat': args.repeat,
              **{k: summary(r) for k, r in rows.items()}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + '\n')
    for k in rows:
        s = report[k]['sim_s_per_wall_s']
        c = report[k]['cpu_ms_per_period']
        print(f'{k:<24} {s["min"]:.2f}-{s["max"]:.2f} x real time (median {s["median"]:.2f}), '
              f'{c["min"]:.2f}-{c["max"]:.2f} ms CPU per period (launcher and nodes)')
    print(f'written: {OUT}')
    bad = [r for rs in rows.values() for r in rs if r['exit_code'] != 0]
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
