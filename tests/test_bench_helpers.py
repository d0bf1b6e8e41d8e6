"""The bench's two baselines (bench/hiccup.py, bench/pattern_floor.py) do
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
    before = time.time()
    r = subprocess.run([sys.executable, str(BENCH / 'hiccup.py'), '0.3'], capture_output=True,
                       text=True, timeout=60)
    after = time.time()
    out = json.loads(r.stdout)
    assert abs(out['seconds'] - 0.3) < 1e-9            # 300 periods of 1 ms, every one measured
    assert 0.0 <= out['p50_us'] <= out['p99_us'] <= out['p999_us'] <= 1e3 * out['max_ms']
    assert out['stalls_over_5ms'] == len(out['events']) >= out['stalls_over_20ms']
    # Every wake-up 0.2 ms late or more, in time order, within the run (the bench's late
    # periods are set beside them); the 5 ms stalls are among them.
    wall = [w[0] for w in out['wakes']]
    assert wall == sorted(wall) and all(w[1] >= 200 for w in out['wakes'])
    assert all(before < t < after for t in wall)
    assert {e['wall_s'] for e in out['events']} <= set(wall)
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


def _bench_ros():
    sys.path.insert(0, str(BENCH))
    try:
        import bench_ros
    finally:
        sys.path.remove(str(BENCH))
    return bench_ros


def test_late_periods_are_found_in_the_bag_from_the_voltage_the_plant_applied():
    b = _bench_ros()
    ms = 1_000_000
    samples = [0, ms, 2 * ms, 3 * ms, 4 * ms]
    command = {0: 1.0, ms: 2.0, 3 * ms: 4.0}          # the sample at 2 ms never answered
    # Applied in the step after each sample: on time, late (the old 1 V), the old 2 V
    # (no answer), on time.
    applied = {ms: 1.0, 2 * ms: 1.0, 3 * ms: 2.0, 4 * ms: 4.0}
    assert b.late_periods(samples, command, applied) == ([ms, 2 * ms], 4)
    # A release's periods apply the driver's voltage: not judged.
    assert b.late_periods(samples, command, applied, [(ms - 1, ms + 1)]) == ([2 * ms], 3)
    # A sample whose next motor sample was not recorded is not judged either.
    del applied[3 * ms]
    assert b.late_periods(samples, command, applied) == ([ms], 3)
    # The pairs are consecutive samples: with one missing, the one after it is judged
    # against the next one there is.
    assert b.late_periods([0, 2 * ms, 4 * ms], {0: 1.0, 2 * ms: 3.0},
                          {2 * ms: 1.0, 4 * ms: 3.0}) == ([], 2)


def test_periods_are_set_beside_the_probes_stalls():
    b = _bench_ros()
    # A 0.3 ms stall from 10.0 s and a 6 ms one from 10.0105 s (on another CPU).
    wakes = [[10.0105, 6000, 1], [10.0, 300, 0]]
    t = [9.9992, 9.9985, 10.0008, 10.0050, 10.0120]
    # The answer is due within 1 ms of the sample; a stall up to 0.25 ms before it counts.
    assert b.near_stalls(t, wakes, 0.2) == [True, False, False, False, True]
    assert b.near_stalls(t, wakes, 1.0) == [False, False, False, False, True]
    assert b.near_stalls(t, [], 0.2) == [False] * 5
    # A long stall begun before a short one still covers a sample after the short one ended.
    assert b.near_stalls([10.005], [[10.000, 9000, 0], [10.003, 300, 1]], 0.2) == [True]
    # The window: from 0.25 ms before the sample to 1 ms after it (0.05 ms inside and out).
    assert b.near_stalls([10.0012, 9.9991], [[10.0, 1000, 0]], 0.2) == [True, True]
    assert b.near_stalls([10.0013, 9.9989], [[10.0, 1000, 0]], 0.2) == [False, False]
    rows = b.late_near_stalls([9.9992, 10.0050], t, wakes, (0.2, 1.0))
    assert [r['late_with_stall'] for r in rows] == [1, 0]
    assert [r['share_of_all_periods_with_stall'] for r in rows] == [0.4, 0.2]
    assert [r['late_share_without_stall'] for r in rows] == [0.2, 0.4]
    # The round trip's tail with the stalled periods left out.
    rtt = [0.004, 0.0003, 0.0002, 0.0004, 0.009]
    r = b.round_trips_apart(t, rtt, wakes)
    assert r['every_period']['n'] == 5 and r['every_period']['max_us'] == 9000.0
    assert r['no_stall']['n'] == 3 and r['no_stall']['max_us'] == 400.0


def test_the_stalls_phase_in_the_wall_clock_period():
    b = _bench_ros()
    # Three stalls around the turn of a 0.1 s period: one 10 ms window holds all of them.
    r = b.stall_phase([0.095, 10.1025, 1.0985])
    assert r == {'phase_ms': 93, 'share': 1.0, 'stalls': 3}
    # The window is 10 ms wide: 9 ms apart fits, 11 ms apart does not.
    assert b.stall_phase([0.0505, 0.0595])['share'] == 1.0
    assert b.stall_phase([0.0505, 0.0615])['share'] == 0.5
    # Spread evenly: each 10 ms window holds a tenth.
    spread = b.stall_phase([k * 0.01 + 0.0055 + 7.0 * k for k in range(10)])
    assert spread['share'] == 0.1 and spread['stalls'] == 10
    assert b.stall_phase([]) == {'phase_ms': None, 'share': 0.0, 'stalls': 0}
