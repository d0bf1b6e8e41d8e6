"""A sine demand through the ROS nodes (lockstep over DDS) equals ``ewb-sim run`` at every
step: ``ewb-bringup --demand`` reaches the demand player, which plays the same
profile on the control-rate grid."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS
from ros_support import BIN, pause_node_during_run, ros_processes_of_this_session

pytestmark = pytest.mark.timeout(300)

SINE = 'sine:15000,3000,5'


def _against_offline(tmp_path, common, steps):
    """The ROS run's trace (in tmp_path/ros) and ``ewb-sim run``'s with the same options."""
    sim = subprocess.run([str(BIN / 'ewb-sim'), 'run', *common, '--out', str(tmp_path / 'sim'),
                          '--no-plot'], capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0, sim.stderr
    a = read_trace_csv(tmp_path / 'ros' / 'trace.csv')
    b = read_trace_csv(tmp_path / 'sim' / 'trace.csv')
    assert a.shape == b.shape == (steps, len(TRACE_COLUMNS))
    assert not np.isnan(a).any()
    return a, b


def test_lockstep_sine_demand_equals_the_offline_run_at_every_step(tmp_path):
    common = ['--demand', SINE, '--reference', 'step', '--mu', '0.6', '--duration', '1.0']
    ros = subprocess.run([str(BIN / 'ewb-bringup'), *common, '--mode', 'lockstep',
                          '--out', str(tmp_path / 'ros')], capture_output=True, text=True,
                         timeout=240, stdin=subprocess.DEVNULL)
    assert ros.returncode == 0, ros.stdout + ros.stderr
    a, b = _against_offline(tmp_path, common, 1000)
    # The demand the controller answered is the profile at every sample, as offline.
    d = TRACE_COLUMNS.index('demand_N')
    assert np.max(np.abs(a[:, d] - b[:, d])) <= 1e-9 * 18000.0
    assert np.ptp(a[500:, d]) == pytest.approx(6000.0, rel=1e-3)       # the sine really ran
    for name in ('clamp_force_N', 'voltage_V', 'mu_hat', 'motor_angle_rad', 'motor_rate_rad_s'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(b[:, i]), 1e-6 * np.max(np.abs(b[:, i])))
        assert np.max(np.abs(a[:, i] - b[:, i]) / scale) <= 1e-9, name
    m_ros = json.loads((tmp_path / 'ros' / 'metrics.json').read_text())
    m_sim = json.loads((tmp_path / 'sim' / 'metrics.json').read_text())
    for key in ('amplitude_ratio', 'phase_lag_deg', 'tracking_rms_error_N',
                'demand_frequency_hz'):
        assert m_ros[key] == pytest.approx(m_sim[key], rel=1e-9), key
    assert 0.9 <= m_ros['amplitude_ratio'] <= 1.1
    assert ros_processes_of_this_session() == []


def test_a_recorder_stopped_mid_run_loses_no_demand(ros, tmp_path):
    """The recorder stopped (SIGSTOP) from 1.5 s to 1.6 s of simulated time while the lockstep
    runs on: every sample of every topic reaches the bag afterwards (the writers' histories
    hold what its transport dropped meanwhile), so the trace still equals the offline run.
    This VM stops processes for up to ~140 ms by itself; the demand's writer once kept too few
    samples. The pause is 0.1 s simulated (0.2-0.4 s of wall time): a 1 s one, over 3 s of
    wall time on a loaded host, once lost every estimate of the controller from the pause on
    (both its topics, 3499 rows), a transport limit of a reader stalled for seconds that this
    test does not claim to cover."""
    common = ['--demand', SINE, '--reference', 'step', '--mu', '0.6', '--duration', '5.0']
    run = subprocess.Popen([str(BIN / 'ewb-bringup'), *common, '--mode', 'lockstep',
                            '--out', str(tmp_path / 'ros'), '--no-plot'],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           stdin=subprocess.DEVNULL)
    out, err, stopped, resumed = pause_node_during_run(run, 'recorder', 1.5, 1.6)
    assert run.returncode == 0, out + err
    assert 1.5 <= stopped < 1.6 <= resumed < 5.0        # the pause lay inside the run
    a, b = _against_offline(tmp_path, common, 5000)
    for name in ('demand_N', 'clamp_force_N', 'voltage_V', 'mu_hat', 'motor_angle_rad'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(b[:, i]), 1e-6 * np.max(np.abs(b[:, i])))
        assert np.max(np.abs(a[:, i] - b[:, i]) / scale) <= 1e-9, name
    assert ros_processes_of_this_session() == []


@pytest.mark.parametrize('args, named', [
    (['--demand', 'abs:20000,2,5'], 'DEPTH=2'),
    (['--demand', 'sine:50000,20000,5'], 'above max_clamp_force_N'),
    (['--corners', 'fl,fr', '--demand', 'fl=step:5000,rl=step:1'], "'rl'"),
    (['--demand', 'step:5000', '--force', '5000'], 'not allowed with')])
def test_bringup_refuses_a_bad_demand_before_starting_anything(tmp_path, args, named):
    r = subprocess.run([str(BIN / 'ewb-bringup'), *args, '--out', str(tmp_path / 'x')],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and named in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr and not (tmp_path / 'x').exists()
    assert ros_processes_of_this_session() == []
