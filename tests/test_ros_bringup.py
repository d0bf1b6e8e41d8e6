"""ewb-bringup over real DDS, nodes in separate processes (issue 3, acceptance 1, 2, 7)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS
from ros_support import (BIN, holds_cpu_latency_request, node_children,
                         ros_processes_of_this_session)

pytestmark = pytest.mark.timeout(300)


def bringup(out, *args, timeout=240):
    return subprocess.run([str(BIN / 'ewb-bringup'), *args, '--out', str(out)],
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def test_lockstep_closed_loop_equals_the_offline_run_at_every_step(tmp_path):
    r = bringup(tmp_path / 'ros', '--mu', '0.6', '--force', '30000', '--mode', 'lockstep')
    assert r.returncode == 0, r.stdout + r.stderr
    sim = subprocess.run([str(BIN / 'ewb-sim'), 'run', '--mu', '0.6', '--force', '30000',
                          '--out', str(tmp_path / 'sim'), '--no-plot'], capture_output=True,
                         timeout=120)
    assert sim.returncode == 0
    ros = read_trace_csv(tmp_path / 'ros' / 'trace.csv')
    off = read_trace_csv(tmp_path / 'sim' / 'trace.csv')
    assert ros.shape == off.shape == (1000, len(TRACE_COLUMNS))      # no period missing
    assert not np.isnan(ros).any()
    for name in ('clamp_force_N', 'voltage_V', 'mu_hat', 'motor_angle_rad', 'mu_true'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(off[:, i]), 1e-6 * np.max(np.abs(off[:, i])))
        assert np.max(np.abs(ros[:, i] - off[:, i]) / scale) <= 1e-9, name
    timing = json.loads((tmp_path / 'ros' / 'timing.json').read_text())
    assert timing['missing_commands'] == 0
    m_ros = json.loads((tmp_path / 'ros' / 'metrics.json').read_text())
    m_off = json.loads((tmp_path / 'sim' / 'metrics.json').read_text())
    assert m_ros['settling_time_s'] == pytest.approx(m_off['settling_time_s'], abs=1e-12)
    assert m_ros['mu_error_final'] == pytest.approx(m_off['mu_error_final'], rel=1e-9)
    assert m_ros['input_energy_J'] == pytest.approx(m_off['input_energy_J'], rel=1e-9)
    assert ros_processes_of_this_session() == []


# A machine stall during the ramp makes the driver release, correctly (README, real-time
# limits): once in ~20 full runs, 2026-12-14, the plant's own wait woke 15.5 ms late and the
# settling took 0.61 s. A second run judges the controller, not the VM.
@pytest.mark.flaky(reruns=1, reruns_delay=1)
@pytest.mark.parametrize('mu', (0.2, 0.35, 0.6))
def test_realtime_1khz_settles_within_0_3_s(tmp_path, mu, report):
    r = bringup(tmp_path, '--mu', str(mu), '--mode', 'realtime', '--duration', '1.0')
    timing = json.loads((tmp_path / 'timing.json').read_text())
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    report(f'realtime 1 kHz, mu_p={mu}: settling {metrics["settling_time_s"]} s, '
           f'late periods {timing.get("late")}/{timing.get("steps")} '
           f'({100 * timing.get("late_share", float("nan")):.1f} %), '
           f'overrun steps {timing.get("overrun_steps")}')
    assert r.returncode == 0, r.stdout + r.stderr
    assert metrics['settling_time_s'] is not None and metrics['settling_time_s'] <= 0.3
    assert metrics['max_abs_voltage_V'] <= 12.0
    assert timing['steps'] >= 1000
    assert ros_processes_of_this_session() == []


def _start_realtime_bringup(tmp_path, duration_s=60):
    """ewb-bringup in realtime; returns once its plant says it is running."""
    from ewb_msgs_py import interface as ifc
    from ros_support import Probe
    probe = Probe((ifc.DIAGNOSTICS,))
    proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mu', '0.35', '--mode', 'realtime',
                             '--duration', str(duration_s), '--out', str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    children = {}
    while (time.monotonic() < deadline and proc.poll() is None
           and not {'plant', 'controller', 'demand', 'recorder'} <= set(children)):
        children = node_children(proc.pid)
        time.sleep(0.2)
    try:
        probe.wait_for(lambda: any(st.message == 'running'
                                   for _, st in probe.statuses('/ewb_plant')), 60, 'the run')
    finally:
        probe.close()
    return proc, children


def _stop_bringup(proc):
    """Cleanup on a failed assertion: SIGINT lets ewb-bringup stop its nodes itself."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def test_a_node_crash_is_reported_and_leaves_no_process_behind(ros, tmp_path):
    proc, children = _start_realtime_bringup(tmp_path)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        time.sleep(1.0)                                   # mid-run
        os.kill(children['plant'], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 1
    assert 'node plant died during the run: killed by SIGKILL' in err, err
    time.sleep(0.5)
    assert ros_processes_of_this_session() == []


def test_killing_bringup_stops_its_nodes(ros, tmp_path):
    """SIGKILL leaves ewb-bringup no chance to clean up: the nodes must notice and stop."""
    proc, children = _start_realtime_bringup(tmp_path)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        # ewb-bringup hands its nodes its own setting: no BLAS thread pool (the user's wins).
        blas = f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '1')}".encode()
        for name in ('plant', 'controller', 'demand', 'recorder'):
            environ = Path(f'/proc/{children[name]}/environ').read_bytes().split(b'\0')
            assert blas in environ, name
        if os.geteuid() == 0:                  # (without the privilege the nodes warn)
            # Realtime as ewb-bringup runs it: the loops first, then the demand they time out,
            # then the bag (each process' main thread; their other threads below it); the
            # loops hold the CPU latency request. (A plant says 'running' just before its
            # loop asks for its priority.)
            want = {'plant': (os.SCHED_FIFO, 50), 'controller': (os.SCHED_FIFO, 50),
                    'demand': (os.SCHED_FIFO, 45), 'recorder': (os.SCHED_FIFO, 40)}
            deadline = time.monotonic() + 10
            while True:
                fifo = {n: (os.sched_getscheduler(children[n]),
                            os.sched_getparam(children[n]).sched_priority) for n in want}
                if fifo == want or time.monotonic() > deadline:
                    break
                time.sleep(0.05)
            assert fifo == want
            assert holds_cpu_latency_request(children['plant'])
            assert holds_cpu_latency_request(children['controller'])
            assert not holds_cpu_latency_request(children['recorder'])
        time.sleep(3.0)
        proc.kill()
        proc.communicate(timeout=10)
    finally:
        _stop_bringup(proc)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and ros_processes_of_this_session():
        time.sleep(0.2)
    assert ros_processes_of_this_session() == []
    # They stopped through their SIGTERM handler (an orderly shutdown), not by dying mid-write.
    for name in children:
        log = (tmp_path / f'{name}.log').read_text(errors='replace')
        assert 'Traceback' not in log and 'Segmentation' not in log, (name, log[-2000:])


def test_bringup_refuses_bad_options_before_starting_anything(tmp_path):
    r = bringup(tmp_path / 'x', '--mu', 'nan', '--mode', 'lockstep')
    assert r.returncode == 2 and '--mu' in r.stderr
    r = bringup(tmp_path / 'x', '--controller', 'full-smc')
    assert r.returncode == 2 and 'full-smc' in r.stderr
    r = bringup(tmp_path / 'x', '--mode', 'realtime', '--cpu-latency-us', '-2')
    assert r.returncode == 2 and '--cpu-latency-us=-2' in r.stderr
    assert not (tmp_path / 'x').exists()
    assert ros_processes_of_this_session() == []


def test_a_node_dying_before_the_run_stops_everything_at_once(tmp_path):
    """A plant that dies while the graph is still connecting: reported at once, exit 1."""
    proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mu', '0.35', '--mode', 'lockstep',
                             '--out', str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        children = {}
        deadline = time.monotonic() + 30
        while 'plant' not in children and time.monotonic() < deadline:
            children = node_children(proc.pid)
            time.sleep(0.02)
        assert 'plant' in children, children
        t_kill = time.monotonic()
        os.kill(children['plant'], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
        t_exit = time.monotonic()
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 1
    assert 'node plant died before the run: killed by SIGKILL' in err, err
    # Noticed and contained at once, not after a connection timeout.
    assert t_exit - t_kill < 10.0
    time.sleep(0.5)
    assert ros_processes_of_this_session() == []


def test_the_run_starts_only_once_every_writer_reaches_every_reader(ros, tmp_path):
    """DDS matching is one-sided: a reader the graph shows can still be unknown to its writer,
    and what is sent before the writer knows it is lost beyond the writer's history (a
    recorder matched late lost a lockstep run's first demands). A reader that the demand
    writer can never match (it asks for a deadline the writer does not offer) holds the start
    until it goes; then the run starts and loses nothing."""
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from ewb_msgs_py import interface as ifc
    from ros_support import Probe, status_values
    probe = Probe((ifc.DIAGNOSTICS,))
    unmatchable = QoSProfile(depth=10, deadline=Duration(nanoseconds=1_000_000))
    sub = probe.node.create_subscription(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                         lambda m: None, unmatchable)
    t0 = time.monotonic()
    proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mode', 'lockstep', '--duration',
                             '0.3', '--out', str(tmp_path / 'out'), '--record',
                             str(tmp_path / 'bag')], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        key = 'readers:' + ifc.topic_in('', ifc.CLAMP_FORCE_DEMAND)

        def demand_readers():
            sts = probe.statuses('/ewb_demand')
            return int(status_values(sts[-1][1]).get(key, -1)) if sts else -1
        # Controller and recorder matched by the writer; the graph shows a third reader.
        probe.wait_for(lambda: demand_readers() == 2, 60, 'the demand writer matched twice')
        time.sleep(2.0)
        probe.wait_for(lambda: probe.statuses('/ewb_plant'), 10, 'a status of the plant')
        plant = [st.message for _, st in probe.statuses('/ewb_plant')]
        assert plant and plant[-1] == 'waiting for start', plant[-3:]
        assert proc.poll() is None
        probe.node.destroy_subscription(sub)
        t_gone = time.monotonic() - t0
        out, err = proc.communicate(timeout=120)
    finally:
        probe.close()
        _stop_bringup(proc)
    assert proc.returncode == 0, out + err
    phases = json.loads((tmp_path / 'out' / 'overhead.json').read_text())
    # bringup's clock starts after t0 (process start), so its start time is an upper bound.
    assert phases['run_started_s'] >= t_gone - 1.0, (phases, t_gone)
    trace = read_trace_csv(tmp_path / 'out' / 'trace.csv')
    assert trace.shape[0] == 300 and not np.isnan(trace).any()
    # Each node's final status is its last word in the bag: the unmatches of its peers
    # stopping beside it publish nothing after it.
    from rclpy.serialization import deserialize_message
    from ewb_recorder.bag import read_raw
    last = {}
    for topic, _, data in read_raw(tmp_path / 'bag'):
        if topic == ifc.DIAGNOSTICS:
            for st in deserialize_message(data, ifc.DiagnosticArray).status:
                last[st.name] = st.message
    assert last['/ewb_controller'] == last['/ewb_demand'] == 'stopped', last


def test_sigint_stops_the_nodes_and_keeps_what_was_recorded(ros, tmp_path):
    """Ctrl-C mid-run: every node stopped in order, the outputs of the part that ran, one line
    saying so, exit 130 (no 'context is invalid' from a middleware shut down underneath)."""
    proc, children = _start_realtime_bringup(tmp_path)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 130, out + err
    assert 'interrupted by SIGINT' in err and 'context' not in err, err
    trace = read_trace_csv(tmp_path / 'trace.csv')
    # The part that ran (the plant said running 1.5 s before the signal), and no more. Once in
    # four full runs (2026-12-14) the trace held 1322 rows, contiguous from t = 0: the plant had
    # simulated 0.34 s less than the run's wall time, nothing was lost (a stall of its own
    # loop, as a joining participant can cause, README real-time limits - not shown).
    assert 1000 <= trace.shape[0] < 60000, trace.shape
    time.sleep(0.5)
    assert ros_processes_of_this_session() == []
    for name in children:
        log = (tmp_path / f'{name}.log').read_text(errors='replace')
        assert 'Traceback' not in log, (name, log[-2000:])
