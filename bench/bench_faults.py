"""The realtime fault campaign as a measurement (``make faults``; ``make bench`` runs it too).

Every fault of the lockstep campaign (``tests/test_faults.py``, exact in simulated time) once
more on the wall clock: ``ewb-bringup --mode realtime --fault SPEC``, each fault repeated
``--repeat`` times, with the machine's own scheduling stalls measured beside every run
(``hiccup.py``, one SCHED_FIFO probe per CPU). What a realtime run can say and a lockstep one
cannot: how long the ERROR took on the wall clock (from the launcher's action to the report's
arrival at the recorder), how often the driver released with no fault at all (a fault-free
baseline from the same session), and what the host did meanwhile. Distributions, not verdicts:
this 2-core VM stalls busy vCPUs for 5-48 ms on a ~0.1 s cadence.

Writes ``out/bench/faults.json`` and prints the table the fail-safe guide quotes.
Usage: ``python bench/bench_faults.py [--repeat N] [--seconds S] [--only NAME_PART]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_ros import hiccup_probe, probe_result  # noqa: E402

from ewb_testing import bringup  # noqa: E402

OUT = Path('out/bench')
#: The fault, and the node whose ERROR reports it.
FAULTS = {
    'controller killed in the hold': ('kill:controller@{T}', '/ewb_plant'),
    'controller stopped 0.2 s in the hold': ('stop:controller@{T}+0.2', '/ewb_plant'),
    'plant killed': ('kill:plant@{T}', '/ewb_controller'),
    'demand player killed': ('kill:demand@{T}', '/ewb_controller'),
    'rogue writer on the command, -12 V': ('rogue-voltage:-12@{T}+0.5', '/ewb_plant'),
    'a second demand player': ('rogue-demand:5000@{T}+0.5', '/ewb_controller'),
    'NaN encoder for 0.2 s': ('nan-encoder@{T}+0.2', '/ewb_controller'),
    'encoder link cut for 0.2 s': ('drop:encoder@{T}+0.2', '/ewb_controller'),
    'demand link cut for 0.5 s': ('drop:demand@{T}+0.5', '/ewb_controller'),
    'command link cut for 0.1 s': ('drop:command@{T}+0.1', '/ewb_plant'),
    'the controller lies +12 V': ('lie:controller:12@{T}', ''),
}
#: Faults the launcher acts on (its action has a wall-clock time); the others act in the nodes,
#: by their own run time, and are timed from the run's start plus T.
LAUNCHER = ('kill', 'stop', 'rogue')


def pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, int(math.ceil(q / 100.0 * len(s))) - 1)]


def one_run(spec: str, seconds: float, t_fault: float, reporter: str) -> dict:
    probes = hiccup_probe(seconds + 60.0)
    with tempfile.TemporaryDirectory() as tmp:
        args = ['--mode', 'realtime', '--mu', '0.6', '--force', '30000',
                '--duration', str(seconds)]
        if spec:
            args += ['--fault', spec.format(T=t_fault)]
        run = bringup(Path(tmp) / 'run', *args, timeout=seconds + 120.0)
        host = probe_result(probes, stop=True)
        out: dict = {'returncode': run.returncode, 'host_stalls_over_5ms':
                     host.get('stalls_over_5ms'), 'host_max_stall_ms': host.get('max_ms')}
        if run.returncode != 0:
            out['error'] = (run.stdout + run.stderr)[-500:]
            return out
        force = run.column('clamp_force_N')
        out['max_clamp_force_N'] = float(max(force))
        timing = json.loads((run.out / 'timing.json').read_text())
        out['failsafe_entries'] = int(timing.get('failsafe_entries', 0))
        out['late_share'] = timing.get('late_share')
        if spec:
            fig = run.figures
            wall = fig.get('wall', {})
            acts = [t for t, what in wall.get('actions_s', [])]
            errors = wall.get('first_errors_s', {})
            if reporter and reporter in errors:
                # From the launcher's action, else from when the run reached T (a node's own
                # port acts by its run time, which starts with the run's).
                out['error_after_s'] = errors[reporter][0] - (acts[0] if acts else t_fault)
                out['error_message'] = errors[reporter][1]
            out['onsets_s'] = fig['onsets_s']
        return out


def summarise(runs: list[dict], expected_releases: int, seconds: float) -> dict:
    ok = [r for r in runs if r['returncode'] == 0]
    lat = [r['error_after_s'] for r in ok if r.get('error_after_s') is not None]
    spurious = [max(0, r['failsafe_entries'] - expected_releases) for r in ok]
    return {
        'runs': len(runs), 'completed': len(ok),
        'error_after_ms': {'median': None if not lat else 1e3 * statistics.median(lat),
                           'p95': None if not lat else 1e3 * pct(lat, 95),
                           'max': None if not lat else 1e3 * max(lat), 'n': len(lat)},
        'spurious_releases_per_min': (60.0 * sum(spurious) / (seconds * len(ok))
                                      if ok else None),
        'max_clamp_force_N': max((r['max_clamp_force_N'] for r in ok), default=None),
        'host_stalls_over_5ms_per_run': [r['host_stalls_over_5ms'] for r in runs],
        'host_max_stall_ms': max((r['host_max_stall_ms'] or 0.0 for r in runs), default=None),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--only', default='')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    t_fault = 1.5
    result: dict = {'date': time.strftime('%Y-%m-%d %H:%M'), 'repeat': args.repeat,
                    'seconds': args.seconds, 'fault_at_s': t_fault, 'faults': {}}
    names = [n for n in FAULTS if args.only in n]
    baseline = [one_run('', args.seconds, t_fault, '') for _ in range(args.repeat)]
    result['fault_free'] = summarise(baseline, 0, args.seconds)
    for name in names:
        spec, reporter = FAULTS[name]
        runs = []
        for i in range(args.repeat):
            runs.append(one_run(spec, args.seconds, t_fault, reporter))
            print(f'  {name} {i + 1}/{args.repeat}: {runs[-1].get("error_after_s")}',
                  file=sys.stderr, flush=True)
        expected = 1 if spec.split(':')[0] in ('kill', 'stop') and 'controller' in spec or \
            spec.startswith(('nan-encoder', 'drop:encoder', 'drop:command')) else 0
        result['faults'][name] = {'spec': spec.format(T=t_fault), 'reported_by': reporter,
                                  **summarise(runs, expected, args.seconds), 'each': runs}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / 'faults.json').write_text(json.dumps(result, indent=2) + '\n')
    print(table(result))
    return 0


def table(result: dict) -> str:
    def ms(v: float | None) -> str:
        return '-' if v is None else f'{v:.1f}'
    base = result['fault_free']
    lines = [f'realtime, {result["repeat"]} runs of {result["seconds"]:g} s per fault, '
             f'{result["date"]}; fault-free: {base["spurious_releases_per_min"]:.2f} '
             'spurious releases/min',
             '| fault | ERROR after, ms: median / p95 / max | spurious releases /min | max '
             'clamp force kN | host stalls >= 5 ms per run |',
             '|---|---|---|---|---|']
    for name, f in result['faults'].items():
        e = f['error_after_ms']
        stalls = f['host_stalls_over_5ms_per_run']
        lines.append(f'| {name} | {ms(e["median"])} / {ms(e["p95"])} / {ms(e["max"])} | '
                     f'{f["spurious_releases_per_min"]:.2f} | '
                     f'{(f["max_clamp_force_N"] or 0) / 1e3:.1f} | '
                     f'{min(s for s in stalls if s is not None)}-'
                     f'{max(s for s in stalls if s is not None)} |')
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
