"""The nodes over real DDS in separate processes, probed from the test.

The probe also plays a peer where a test needs one: the encoder and demand source of a
controller (``encoder_source``/``demand_source`` name it), the command source of a plant.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from ewb_msgs_py import cdr, interface as ifc
from ros_support import (BIN, NodeProcess, Probe, all_finite, get_parameters,
                         holds_cpu_latency_request, ros_processes_of_this_session,
                         set_parameters)

pytestmark = pytest.mark.timeout(240)

ALL_TOPICS = (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PAD_MU, ifc.PLANT_MOTOR, ifc.MOTOR_VOLTAGE,
              ifc.PAD_MU_ESTIMATE, ifc.CLAMP_FORCE_ESTIMATE, ifc.CLAMP_FORCE_DEMAND,
              ifc.DIAGNOSTICS)
PLANT, CONTROLLER, DEMAND = '/ewb_plant', '/ewb_controller', '/ewb_demand'


@pytest.fixture
def loop_20kN(ros, tmp_path):
    """Plant, controller and demand player in lockstep holding 20 kN at mu_p 0.35."""
    probe = Probe(ALL_TOPICS)
    nodes = [NodeProcess('plant', 'ewb-plant', {'pad_mu': '0.35', 'mode': 'lockstep'}, tmp_path),
             NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep'}, tmp_path),
             NodeProcess('demand', 'ewb-demand', {'profile': 'step:20000', 'mode': 'lockstep'},
                         tmp_path)]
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


def messages_of(probe, name):
    return [st.message for _, st in probe.statuses(name)]


def test_runtime_pad_mu_change_is_tracked(loop_20kN):
    probe, nodes = loop_20kN
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= 1.0, 60, 'sim time 1 s')
    results = set_parameters(PLANT, {'pad_mu': '0.55'})
    assert results[0].successful, results[0].reason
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
    # Every sample names its writer (the source tag the readers bind to).
    assert {m.header.frame_id for _, m in probe.messages(ifc.ENCODER)} == {PLANT}
    assert {m.header.frame_id for _, m in probe.messages(ifc.MOTOR_VOLTAGE)} == {CONTROLLER}
    assert {m.header.frame_id for _, m in probe.messages(ifc.CLAMP_FORCE_DEMAND)} == {DEMAND}


def test_refused_parameter_changes_leave_the_old_values(loop_20kN):
    probe, nodes = loop_20kN
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= 0.3, 60, 'sim time 0.3 s')
    res = set_parameters(CONTROLLER, {'pad_mu_min': 1.5})
    assert not res[0].successful and 'pad_mu_min' in res[0].reason
    res = set_parameters(PLANT, {'screw_efficiency': 1.5})
    assert not res[0].successful
    res = set_parameters(PLANT, {'pad_mu': 'banana'})
    assert not res[0].successful and 'banana' in res[0].reason
    assert get_parameters(CONTROLLER, ['pad_mu_min']) == {'pad_mu_min': 0.0}
    assert get_parameters(PLANT, ['screw_efficiency', 'pad_mu']) == {
        'screw_efficiency': 0.65, 'pad_mu': '0.35'}
    t_now = probe.last_stamp_s(ifc.ENCODER)
    probe.wait_for(lambda: probe.last_stamp_s(ifc.ENCODER) >= t_now + 0.5, 60, '0.5 s more')
    ok, where = all_finite(probe, ALL_TOPICS)
    assert ok, where
    # Each node's diagnostics under its fully qualified name. Statuses come at 1 Hz and the
    # probe may have matched one node's diagnostics writer an announcement period late.
    def names():
        return {st.name for _, arr in probe.messages(ifc.DIAGNOSTICS) for st in arr.status}
    probe.wait_for(lambda: {PLANT, CONTROLLER, DEMAND} <= names(), 10,
                   'a status from each node')


def _play_clock(probe, qos, until_ms, played, what):
    """/clock every 5 ms up to ``until_ms``, then that time again at each poll until
    ``played()``: the player reads /clock best effort, and a writer can match its reader
    before the reader knows the writer, so a single pass can be lost (CI, 2026-12-14)."""
    pub = probe.node.create_publisher(ifc.Clock, ifc.CLOCK, qos)
    probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the player on /clock')
    # And the probe on the player's demand before any is played (its history is no replay).
    probe.wait_writers(ifc.CLAMP_FORCE_DEMAND)
    # A pass lost before the reader knows this writer only delays the player: the first /clock
    # it takes has it publish every period from 0 on (a gap is no jump below max_catch_up_s).
    for k in range(0, until_ms + 1, 5):             # the plant's /clock: every 5 ms
        pub.publish(cdr.encode_clock(k * 1_000_000))
    def played_or_again() -> bool:
        if played():
            return True
        pub.publish(cdr.encode_clock(until_ms * 1_000_000))
        return False
    probe.wait_for(played_or_again, 10, what)
    return pub


@pytest.mark.parametrize('clock_qos', ('reliable', 'best_effort'))
def test_demand_player_plays_a_csv_profile_on_the_clock_grid(ros, tmp_path, clock_qos):
    """Lockstep: samples on the rate grid, stamped with their time, lookahead ahead of /clock;
    driven by the suite's reliable clock and by a standard best-effort volatile one alike."""
    path = tmp_path / 'demand.csv'
    path.write_text('t,clamp_force_N\n0.0,0\n0.05,10000\n0.08,10000\n0.1,2500\n')
    probe = Probe((ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS))
    demand = NodeProcess('demand', 'ewb-demand', {'profile': f'csv:{path}', 'mode': 'lockstep',
                                                  'rate_hz': 1000.0, 'lookahead_s': 0.02},
                         tmp_path)
    qos = ifc.CLOCK_PUBLISH_QOS if clock_qos == 'reliable' else ifc.CLOCK_QOS
    try:
        _play_clock(probe, qos, 120, lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 141,
                    'samples up to /clock + lookahead')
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


def test_demand_player_bounds_its_catch_up_after_a_clock_jump(ros, tmp_path):
    """+3600 s on /clock: a bounded skip (WARN naming it), then play on; a stop still works."""
    probe = Probe((ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS))
    demand = NodeProcess('demand', 'ewb-demand', {'profile': 'step:1000', 'mode': 'lockstep'},
                         tmp_path)
    try:
        pub = _play_clock(probe, ifc.CLOCK_PUBLISH_QOS, 50,
                          lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 71, 'the first part')
        before = probe.count(ifc.CLAMP_FORCE_DEMAND)
        pub.publish(cdr.encode_clock(3600_050_000_000))
        probe.wait_for(lambda: any('jumped ahead' in m for m in messages_of(probe, DEMAND)), 10,
                       'the WARN')
        # The lookahead's worth from the new time (21 samples), not an hour of them.
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= before + 21, 10,
                       'the samples from the new time')
        code = demand.stop()
    finally:
        demand.stop()
        probe.close()
    assert code == 0, demand.log()[-2000:]
    assert probe.count(ifc.CLAMP_FORCE_DEMAND) == before + 21
    stamps = [ifc.stamp_to_s(m.header.stamp) for _, m in probe.messages(ifc.CLAMP_FORCE_DEMAND)]
    assert max(stamps) == pytest.approx(3600.07, abs=1e-9)


def test_demand_player_refuses_a_lookahead_its_lockstep_readers_cannot_hold():
    """(lookahead_s + max_catch_up_s) * rate_hz samples may go out at once; the lockstep
    readers keep ifc.DEEP_DEMAND_QOS.depth (5000): 4.5 s at 1 kHz would drop the oldest."""
    r = subprocess.run([str(BIN / 'ewb-demand'), '--ros-args', '-p', 'lookahead_s:=4.5'],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert 'lookahead_s=4.5' in r.stderr and '5501 samples' in r.stderr, r.stderr
    # Realtime publishes no bursts: the same lookahead is accepted there.
    from ewb_controller.config import DemandConfig
    from ewb_controller.demand_node import check_burst
    from ewb_runtime.pacer import PacerConfig
    check_burst(PacerConfig(mode='realtime'), DemandConfig(lookahead_s=4.5))
    check_burst(PacerConfig(), DemandConfig(lookahead_s=3.9))       # 4901 samples: held
    with pytest.raises(ValueError, match='5501 samples'):
        check_burst(PacerConfig(), DemandConfig(lookahead_s=4.5))


def test_demand_player_refuses_a_bad_profile_at_start_and_at_runtime(ros, tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,clamp_force_N\n0,0\n0.1,nan\n')
    r = subprocess.run([str(BIN / 'ewb-demand'), '--ros-args', '-p', f'profile:=csv:{bad}'],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    # One line naming the file and the row, exit code 2: the user's input, not a crash.
    assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
    assert 'refused to start' in r.stderr and 'line 3' in r.stderr and str(bad) in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    demand = NodeProcess('demand', 'ewb-demand', {'profile': 'step:1000', 'mode': 'realtime',
                                                  'rate_hz': 50.0}, tmp_path)
    try:
        [res] = set_parameters(DEMAND, {'profile': f'csv:{bad}'})
        assert not res.successful and 'line 3' in res.reason
        [res] = set_parameters(DEMAND, {'profile': 'sine:1000,5000,1'})
        assert not res.successful and '-4000 N' in res.reason
        assert get_parameters(DEMAND, ['profile']) == {'profile': 'step:1000'}
    finally:
        code = demand.stop()
    assert code == 0, demand.log()[-2000:]


ROOT = pytest.mark.skipif(os.geteuid() != 0, reason='needs root (SCHED_FIFO, PM QoS)')


@ROOT
def test_a_loop_holds_its_cpu_latency_request_while_it_runs(ros, tmp_path):
    """cpu_latency_us: the node holds the PM QoS request while it runs (lockstep too) and the
    kernel's bound is 0 meanwhile; by default (-1) nothing is asked."""
    plain = NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep'}, tmp_path)
    try:
        probe = Probe((ifc.DIAGNOSTICS,))
        # Two statuses: a second after its start, its loop is entered.
        probe.wait_for(lambda: len(probe.statuses(CONTROLLER)) >= 2, 30, 'the controller')
        probe.close()
        by_default = holds_cpu_latency_request(plain.proc.pid)
    finally:
        assert plain.stop() == 0, plain.log()[-2000:]
    node = NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep', 'cpu_latency_us': 0},
                       tmp_path)
    try:
        probe = Probe((ifc.DIAGNOSTICS,))
        probe.wait_for(lambda: holds_cpu_latency_request(node.proc.pid), 30, 'the request')
        probe.close()
        held = True
        with open('/dev/cpu_dma_latency', 'rb') as f:
            bound_us = int.from_bytes(f.read(4), sys.byteorder, signed=True)
    finally:
        code = node.stop()
    assert code == 0, node.log()[-2000:]
    assert not by_default
    assert held and bound_us == 0
