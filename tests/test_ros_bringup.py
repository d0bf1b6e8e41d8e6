"""ewb-bringup over real DDS, nodes in separate processes."""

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
from ewb_testing import assert_same_run
from ros_support import (BIN, node_children,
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



def _start_bringup(tmp_path, sim_s=0.5, duration_s=60):
    """A long lockstep ewb-bringup; returns once its plant has simulated ``sim_s``."""
    from ewb_msgs_py import interface as ifc
    from ros_support import Probe, status_values
    probe = Probe((ifc.DIAGNOSTICS,))
    proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mu', '0.35', '--duration',
                             str(duration_s), '--out', str(tmp_path), '--overwrite'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        def simulated() -> float:
            sts = probe.statuses('/ewb_plant')
            return float(status_values(sts[-1][1]).get('sim_time_s', -1)) if sts else -1.0
        probe.wait_for(lambda: simulated() >= sim_s, 60, f'{sim_s} s simulated')
        children = node_children(proc.pid)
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
    proc, children = _start_bringup(tmp_path)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        os.kill(children['plant'], signal.SIGKILL)        # mid-run, not planned
        out, err = proc.communicate(timeout=60)
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 1
    assert 'node plant died during the run: killed by SIGKILL' in err, err
    assert ros_processes_of_this_session() == []


def test_killing_bringup_stops_its_nodes(ros, tmp_path):
    """SIGKILL leaves ewb-bringup no chance to clean up: the nodes must notice and stop."""
    from ros_support import Probe
    proc, children = _start_bringup(tmp_path)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        # ewb-bringup hands its nodes its own setting: no BLAS thread pool (the user's wins).
        blas = f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '1')}".encode()
        for name in ('plant', 'controller', 'demand', 'recorder'):
            environ = Path(f'/proc/{children[name]}/environ').read_bytes().split(b'\0')
            assert blas in environ, name
        proc.kill()
        proc.communicate(timeout=10)
    finally:
        _stop_bringup(proc)
    # Each node gets SIGTERM from the kernel (its parent died) and stops in order.
    probe = Probe(())
    try:
        probe.wait_for(lambda: not ros_processes_of_this_session(), 30, 'every node to stop')
    finally:
        probe.close()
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
    r = bringup(tmp_path / 'x', '--lockstep-patience', '0')
    assert r.returncode == 2 and '--lockstep-patience=0: 0.001 to 3600 s' in r.stderr
    assert not (tmp_path / 'x').exists()
    assert ros_processes_of_this_session() == []


def test_a_node_dying_before_the_run_stops_everything_at_once(tmp_path):
    """A plant that dies while the graph is still connecting: reported at once, exit 1."""
    proc = subprocess.Popen([str(BIN / 'ewb-bringup'), '--mu', '0.35', '--mode', 'lockstep',
                             '--out', str(tmp_path), '--overwrite'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        children = {}
        deadline = time.monotonic() + 30
        while 'plant' not in children and time.monotonic() < deadline:
            children = node_children(proc.pid)
            time.sleep(0.02)
        assert 'plant' in children, children
        os.kill(children['plant'], signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 1
    assert 'node plant died before the run: killed by SIGKILL' in err, err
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
    proc, children = _start_bringup(tmp_path, sim_s=1.5)
    try:
        assert {'plant', 'controller', 'demand', 'recorder'} <= set(children), children
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        _stop_bringup(proc)
    assert proc.returncode == 130, out + err
    assert 'interrupted by SIGINT' in err and 'context' not in err, err
    trace = read_trace_csv(tmp_path / 'trace.csv')
    # The part that ran (at least the 1.5 s simulated before the signal), contiguous from 0.
    assert 1500 <= trace.shape[0] < 60000, trace.shape
    assert np.allclose(np.diff(trace[:, 0]), 1e-3) and not np.isnan(trace).any()
    assert ros_processes_of_this_session() == []
    for name in children:
        log = (tmp_path / f'{name}.log').read_text(errors='replace')
        assert 'Traceback' not in log, (name, log[-2000:])


def test_the_pi_baseline_runs_through_the_nodes_equal_to_its_offline_run(ewb_run, ewb_offline):
    """The PI baseline reads the plant's clamp force, a wrench tagged with the pad's frame:
    through the nodes it must get every sample (it was refused as a foreign writer and the run
    timed out with no control period), step for step the offline run."""
    args = ('--controller', 'pi', '--mu', '0.35', '--force', '20000', '--duration', '0.4')
    ros = ewb_run(*args).check()
    off = ewb_offline(*args).check()
    assert not ros.given_up_waits()
    assert_same_run(ros, off)
    force = off.column('clamp_force_N')
    assert abs(force[-1] - 20000.0) < 0.02 * 20000.0     # the baseline does track
