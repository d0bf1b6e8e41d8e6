"""Benchmark (not a test): bounded memory over a long realtime run.

A realtime 1 kHz run through ``ewb-bringup`` with the recorder on, for ``--minutes`` (default 10).
Every 10 s the resident set size of every process of the run (the launcher and each node) is
read from /proc; reported per process: RSS after the first minute (start-up transients are over
by then), at the end, the growth between them and its rate per hour. Written to
``out/bench/longrun.json``.

Usage: python bench/bench_longrun.py [--minutes M]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ewb_bringup.processes import node_children

BIN = Path(sys.executable).parent
OUT = Path(__file__).resolve().parents[1] / 'out' / 'bench'
NODES = ('plant', 'controller', 'demand', 'recorder')


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    args = ap.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    # The nodes' middleware settings, for this process's participants too; after the range,
    # which they depend on (ewb_runtime.middleware).
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    duration = args.minutes * 60.0
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mode', 'realtime', '--duration',
                                 str(duration), '--mu', '0.35', '--out', f'{tmp}/run',
                                 '--timeout', str(duration + 300),
                                 '--record', f'{tmp}/bag'], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        pids: dict[str, int] = {}
        deadline = time.monotonic() + 60
        while len(pids) < len(NODES) and time.monotonic() < deadline:
            pids = node_children(proc.pid)
            time.sleep(0.5)
        pids['bringup'] = proc.pid
        samples: dict[str, list[tuple[float, int]]] = {n: [] for n in pids}
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < duration + 120:
            now = time.monotonic() - t0
            for name, pid in pids.items():
                kib = rss_kib(pid)
                if kib is not None:
                    samples[name].append((now, kib))
            time.sleep(10.0)
        try:
            out, err = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        timing = json.loads(Path(f'{tmp}/run/timing.json').read_text()) \
            if Path(f'{tmp}/run/timing.json').exists() else {}
        bag_bytes = sum(p.stat().st_size for p in Path(f'{tmp}/bag').glob('*.mcap'))
    report: dict[str, object] = {'minutes': args.minutes, 'exit_code': proc.returncode,
                                 'bag_bytes': bag_bytes, 'timing': timing, 'processes': {}}
    print(f'{"process":12s} {"RSS@1min MiB":>12s} {"RSS@end MiB":>12s} {"growth MiB":>10s} '
          f'{"MiB/h":>8s}')
    for name, s in samples.items():
        # The run itself: from the first minute to its end. After it the launcher reads the
        # whole bag back to write trace.csv and metrics.json - reported apart (max_after_run).
        after = [kib for t, kib in s if 60.0 <= t <= duration]
        later = [kib for t, kib in s if t > duration]
        if len(after) < 2:
            continue
        t_first = next(t for t, _ in s if t >= 60.0)
        growth = (after[-1] - after[0]) / 1024.0
        hours = (max(t for t, _ in s if t <= duration) - t_first) / 3600.0
        row = {'rss_after_1min_mib': after[0] / 1024.0, 'rss_end_mib': after[-1] / 1024.0,
               'growth_mib': growth, 'growth_mib_per_h': growth / hours if hours else None,
               'max_mib': max(after) / 1024.0,
               'max_after_run_mib': max(later) / 1024.0 if later else None}
        report['processes'][name] = row  # type: ignore[index]
        print(f'{name:12s} {row["rss_after_1min_mib"]:12.1f} {row["rss_end_mib"]:12.1f} '
              f'{growth:10.2f} {row["growth_mib_per_h"] or 0.0:8.2f}')
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / 'longrun.json').write_text(json.dumps(report, indent=2) + '\n')
    print(f'exit code {proc.returncode}; bag {bag_bytes / 1e6:.0f} MB; '
          f'late share {timing.get("late_share")}')
    if proc.returncode != 0:
        print(err[-2000:], file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
