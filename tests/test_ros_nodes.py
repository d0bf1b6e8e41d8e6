"""The nodes over real DDS in separate processes, probed from the test (issue 3, acc. 3-5)."""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ros_support import (BIN, INJECTED, NodeProcess, Probe, all_finite, get_parameters,
                         ros_processes_of_this_session, set_parameters)

pytestmark = pytest.mark.timeout(240)

ALL_TOPICS = (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PAD_MU, ifc.PLANT_MOTOR, ifc.MOTOR_VOLTAGE,
              ifc.PAD_MU_ESTIMATE, ifc.CLAMP_FORCE_ESTIMATE, ifc.CLAMP_FORCE_DEMAND,
              ifc.DIAGNOSTICS)


@pytest.fixture
def loop_20kN(ros, tmp_path):
    """Plant, controller and demand player in lockstep holding 20 kN at mu_p 0.35."""
    probe = Probe(ALL_TOPICS)
    nodes = [NodeProcess('plant', 'ewb-plant', {'pad_mu': '0.35', 'mode': 'lockstep'}, tmp_path),
             NodeProcess('controller', 'ewb-controller',
                         {'mode': 'lockstep', 'use_sim_time': True}, tmp_path),
             NodeProcess('demand', 'ewb-demand', {'profile': 'step:20000', 'mode': 'lockstep',
                                                  'use_sim_time': True}, tmp_path)]
    yield probe, nodes
    codes = {n.name: n.stop() for n in nodes}
    probe.close()
    assert codes == {'plant': 0, 'controller': 0, 'demand': 0}, (
        codes, [n.log()[-2000:] for n in nodes])
    assert ros_processes_of_this_session() == []


def series(probe, topic, get):
    msgs = probe.messages(topic)
    t = np.array([ifc.stamp_to_s(m.header.stamp) for _, m in msgs])
    v = np.array([get(m) for _, m in msgs])
    return t, v


def test_runtime_pad_mu_change_is_tracked(loop_20kN):
    probe, nodes = loop_20kN
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= 1.0, 60, 'sim time 1 s')
    results = set_parameters('ewb_plant', {'pad_mu': '0.55'})
    assert results[0].successful, results[0].reason
    t_mu, mu = series(probe, ifc.PAD_MU, lambda m: m.vector.x)
    probe.wait_for(lambda: probe.count(ifc.PAD_MU) and
                   series(probe, ifc.PAD_MU, lambda m: m.vector.x)[1][-1] == 0.55, 30,
                   'the new mu to reach the plant')
    t_mu, mu = series(probe, ifc.PAD_MU, lambda m: m.vector.x)
    t_change = t_mu[np.flatnonzero(mu == 0.55)[0]]
    probe.wait_for(lambda: probe.last_stamp_s(ifc.PAD_MU_ESTIMATE) >= t_change + 2.0, 60,
                   '2 s after the change')
    t_hat, mu_hat = series(probe, ifc.PAD_MU_ESTIMATE, lambda m: m.vector.x)
    steady = np.mean(mu_hat[t_hat >= t_hat[-1] - 0.2])
    assert abs(steady - 0.55) < 0.01
    after = t_hat >= t_change + 0.5
    assert np.max(np.abs(mu_hat[after] - steady)) <= 0.01
    t_f, force = series(probe, ifc.CLAMP_FORCE, lambda m: m.wrench.force.z)
    hold = t_f >= 0.5
    assert np.max(np.abs(force[hold] - 20000.0)) <= 0.05 * 20000.0
    # The estimate really moved, and no sample is missing around the change.
    assert mu_hat[t_hat < t_change].max() < 0.4
    t_enc, _ = series(probe, ifc.ENCODER, lambda m: m.position[0])
    assert np.allclose(np.diff(t_enc), 1e-3, atol=1e-9)


def _diag_messages(probe, name):
    return [st.message for _, st in probe.statuses(name)]


def test_bad_inputs_are_refused_reported_and_the_loop_keeps_tracking(loop_20kN):
    probe, nodes = loop_20kN
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= 0.5, 60, 'sim time 0.5 s')
    pub_demand = probe.node.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                             ifc.LATCHED_QOS)
    pub_volt = probe.node.create_publisher(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE,
                                           ifc.CONTROL_QOS)
    probe.wait_for(lambda: pub_demand.get_subscription_count() > 0
                   and pub_volt.get_subscription_count() > 0, 10, 'matching')
    time.sleep(0.5)
    # Stamp 0: a refused demand must not count as progress of the demand stream either.
    for bad in (math.nan, math.inf, -100.0, 1.0e9):
        msg = ifc.wrench_msg(0, bad)
        msg.header.frame_id = INJECTED
        pub_demand.publish(msg)
    for bad in (math.nan, -math.inf):
        msg = ifc.scalar_msg(0, bad)
        msg.header.frame_id = INJECTED
        pub_volt.publish(msg)
    probe.wait_for(lambda: sum('refused clamp_force_demand' in m for m in
                               _diag_messages(probe, 'ewb_controller')) >= 4, 20,
                   'four demand refusals on /diagnostics')
    probe.wait_for(lambda: sum('refused motor_voltage' in m for m in
                               _diag_messages(probe, 'ewb_plant')) >= 2, 20,
                   'two voltage refusals on /diagnostics')
    msgs = _diag_messages(probe, 'ewb_controller')
    for text in ('nan', 'inf', '-100.0', '1000000000.0'):
        assert any(f'clamp_force_demand={text}' in m for m in msgs), (text, msgs)
    # Rejected parameter changes leave the old values, read back through the services.
    res = set_parameters('ewb_controller', {'pad_mu_min': 1.5})
    assert not res[0].successful and 'pad_mu_min' in res[0].reason
    res = set_parameters('ewb_plant', {'screw_efficiency': 1.5})
    assert not res[0].successful
    res = set_parameters('ewb_plant', {'pad_mu': 'banana'})
    assert not res[0].successful and 'banana' in res[0].reason
    assert get_parameters('ewb_controller', ['pad_mu_min']) == {'pad_mu_min': 0.0}
    assert get_parameters('ewb_plant', ['screw_efficiency', 'pad_mu']) == {
        'screw_efficiency': 0.65, 'pad_mu': '0.35'}
    t_now = probe.last_stamp_s(ifc.ENCODER)
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= t_now + 1.0, 60, 'one more second')
    ok, where = all_finite(probe, ALL_TOPICS)
    assert ok, where
    t_f, force = series(probe, ifc.CLAMP_FORCE, lambda m: m.wrench.force.z)
    assert np.max(np.abs(force[t_f >= 0.3] - 20000.0)) <= 0.02 * 20000.0
    assert all(n.alive() for n in nodes)


def test_encoder_silence_is_an_error_within_the_timeout_and_recovers(ros, tmp_path, report):
    timeout, period = 0.05, 1e-3
    probe = Probe((ifc.DIAGNOSTICS, ifc.MOTOR_VOLTAGE, ifc.PAD_MU_ESTIMATE))
    ctrl = NodeProcess('controller', 'ewb-controller',
                       {'mode': 'realtime', 'encoder_timeout_s': timeout}, tmp_path)
    pub = probe.node.create_publisher(ifc.JointState, ifc.ENCODER, ifc.CONTROL_QOS)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the controller')
        time.sleep(0.5)

        def stream(seconds, t0_ns):
            k, start, last = 0, time.monotonic(), None
            while time.monotonic() - start < seconds:
                pub.publish(ifc.encoder_msg(t0_ns + k * 1_000_000, 10.0, 0.0))
                last = time.monotonic()
                k += 1
                time.sleep(max(0.0, start + k * period - time.monotonic()))
            return last, k
        last_sent, k = stream(0.3, 0)
        probe.wait_for(lambda: any(st.message.startswith('encoder silent')
                                   for _, st in probe.statuses('ewb_controller')), 5,
                       'ERROR on /diagnostics')
        t_err, st_err = next((t, st) for t, st in probe.statuses('ewb_controller')
                             if st.message.startswith('encoder silent'))
        assert st_err.level == b'\x02'                                  # ERROR
        latency = t_err - last_sent
        silent_for = float(next(kv.value for kv in st_err.values if kv.key == 'silent_for_s'))
        report(f'encoder silence: the controller declared ERROR {1e3 * silent_for:.2f} ms after '
               f'the last sample arrived, the probe saw it {1e3 * latency:.1f} ms after the last '
               f'publish (timeout {1e3 * timeout:.0f} ms, period {1e3 * period:.0f} ms)')
        # The node's own decision: strictly within the timeout plus one period.
        assert timeout < silent_for <= timeout + period
        # Seen from outside: the same, plus what DDS delivery to this probe can add when busy.
        assert timeout <= latency <= timeout + period + 0.010
        # One hold command, finite, after the answers.
        volts = probe.messages(ifc.MOTOR_VOLTAGE)
        assert math.isfinite(volts[-1][1].vector.x)
        answered_before = len(volts)
        stream(0.2, (k + 1000) * 1_000_000)
        probe.wait_for(lambda: any(st.message == 'encoder samples resumed'
                                   for _, st in probe.statuses('ewb_controller')), 5,
                       'recovery on /diagnostics')
        assert len(probe.messages(ifc.MOTOR_VOLTAGE)) > answered_before + 100
        ok, where = all_finite(probe, (ifc.MOTOR_VOLTAGE, ifc.PAD_MU_ESTIMATE))
        assert ok, where
    finally:
        code = ctrl.stop()
        probe.close()
    assert code == 0, ctrl.log()[-2000:]


def test_demand_player_plays_a_csv_profile_on_the_clock_grid(ros, tmp_path):
    """Lockstep: samples on the rate grid, stamped with their time, lookahead ahead of /clock."""
    from rosgraph_msgs.msg import Clock
    path = tmp_path / 'demand.csv'
    path.write_text('t,clamp_force_N\n0.0,0\n0.05,10000\n0.08,10000\n0.1,2500\n')
    probe = Probe((ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS))
    demand = NodeProcess('demand', 'ewb-demand', {'profile': f'csv:{path}', 'mode': 'lockstep',
                                                  'use_sim_time': True, 'rate_hz': 1000.0,
                                                  'lookahead_s': 0.02}, tmp_path)
    pub = probe.node.create_publisher(Clock, ifc.CLOCK, ifc.CONTROL_QOS)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the player on /clock')
        time.sleep(0.5)
        for k in range(0, 121, 5):                 # the plant's /clock: every 5 ms up to 0.12 s
            pub.publish(Clock(clock=ifc.ns_to_stamp(k * 1_000_000)))
            time.sleep(0.005)
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 141, 10,
                       'samples up to /clock + lookahead')
        time.sleep(0.3)
    finally:
        code = demand.stop()
        probe.close()
    assert code == 0, demand.log()[-2000:]
    t, f = series(probe, ifc.CLAMP_FORCE_DEMAND, lambda m: m.wrench.force.z)
    assert len(t) == 141                          # 0 .. 0.14 s: /clock 0.12 s + 0.02 s ahead
    assert np.allclose(t, np.arange(141) * 1e-3, atol=1e-12, rtol=0)
    expected = np.interp(t, [0.0, 0.05, 0.08, 0.1], [0.0, 10000.0, 10000.0, 2500.0])
    assert np.max(np.abs(f - expected)) <= 1e-9
    assert ros_processes_of_this_session() == []


def test_demand_player_refuses_a_bad_profile_at_start_and_at_runtime(ros, tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,clamp_force_N\n0,0\n0.1,nan\n')
    r = subprocess.run([str(BIN / 'ewb-demand'), '--ros-args', '-p', f'profile:=csv:{bad}'],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    # One line naming the file and the row, exit code 2: the user's input, not a crash.
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    assert 'refused to start' in r.stderr and 'line 3' in r.stderr and str(bad) in r.stderr
    demand = NodeProcess('demand', 'ewb-demand', {'profile': 'step:1000', 'mode': 'realtime',
                                                  'rate_hz': 50.0}, tmp_path)
    try:
        [res] = set_parameters('ewb_demand', {'profile': f'csv:{bad}'})
        assert not res.successful and 'line 3' in res.reason
        [res] = set_parameters('ewb_demand', {'profile': 'sine:1000,5000,1'})
        assert not res.successful and '-4000 N' in res.reason
        assert get_parameters('ewb_demand', ['profile']) == {'profile': 'step:1000'}
    finally:
        code = demand.stop()
    assert code == 0, demand.log()[-2000:]
