"""The bench's two baselines built for issue 9 (bench/hiccup.py, bench/pattern_floor.py) do
what their docstrings say: the figures of `make bench` rest on them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / 'bench'


def test_the_hiccup_probe_measures_every_period_and_reports_on_sigterm():
    r = subprocess.run([sys.executable, str(BENCH / 'hiccup.py'), '0.3'], capture_output=True,
                       text=True, timeout=60)
    out = json.loads(r.stdout)
    assert abs(out['seconds'] - 0.3) < 1e-9            # 300 periods of 1 ms, every one measured
    assert 0.0 <= out['p50_us'] <= out['p99_us'] <= out['p999_us'] <= 1e3 * out['max_ms']
    assert out['stalls_over_5ms'] == len(out['events']) >= out['stalls_over_20ms']
    # Pinned to a CPU: that CPU's figures, and its steal time beside them.
    cpu = min(os.sched_getaffinity(0))
    r = subprocess.run([sys.executable, str(BENCH / 'hiccup.py'), '0.3', '90', str(cpu)],
                       capture_output=True, text=True, timeout=60)
    pinned = json.loads(r.stdout)
    assert pinned['cpu'] == cpu and abs(pinned['seconds'] - 0.3) < 1e-9
    assert pinned['steal_ms'] >= 0.0
    # The bench's probe: one per CPU, merged (every CPU reported, the stalls in time order).
    sys.path.insert(0, str(BENCH))
    try:
        import bench_ros
    finally:
        sys.path.remove(str(BENCH))
    merged = bench_ros.probe_result(bench_ros.hiccup_probe(0.3))
    assert sorted(m['cpu'] for m in merged['per_cpu']) == sorted(os.sched_getaffinity(0))
    assert all(abs(m['seconds'] - 0.3) < 1e-9 for m in merged['per_cpu'])
    starts = [e['wall_s'] for e in merged['events']]
    assert starts == sorted(starts)
    # Ended early: what was measured is reported, not lost.
    p = subprocess.Popen([sys.executable, str(BENCH / 'hiccup.py'), '60'],
                         stdout=subprocess.PIPE, text=True)
    time.sleep(1.5)
    p.send_signal(signal.SIGTERM)
    early = json.loads(p.communicate(timeout=30)[0])
    assert 0.1 < early['seconds'] < 60.0


def test_the_pattern_floor_runs_the_lockstep_pattern_with_a_sink():
    sys.path.insert(0, str(BENCH))
    try:
        import bench_ros
    finally:
        sys.path.remove(str(BENCH))
    # Lockstep-like (unpaced): every period answered; the plant waited for all three readers
    # of its encoder (controller, player, sink) before it began.
    out = bench_ros.pattern_floor(seconds=1.0)
    assert out['periods'] > 100 and out['per_s'] > 100.0
    assert out['rtt_p50_us'] <= out['rtt_p99_us'] <= out['rtt_max_us']
    # Two corners: one plant per corner, the slowest one's figures.
    two = bench_ros.pattern_floor(seconds=1.0, corners='fl,fr')
    assert two['periods'] > 50
