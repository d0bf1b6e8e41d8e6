"""The nodes over real DDS in separate processes, probed from the test.

The probe also plays a peer where a test needs one: the encoder and demand source of a
controller (``encoder_source``/``demand_source`` name it), the command source of a plant.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from ewb_msgs_py import cdr, interface as ifc
from ros_support import (BIN, NodeProcess, Probe, all_finite, get_parameters,
                         holds_cpu_latency_request, ros_processes_of_this_session,
                         set_parameters, stat_fields, status_values)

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


class EncoderStream:
    """The probe as the plant: encoder samples at 1 kHz stamped with the wall clock."""

    def __init__(self, probe: Probe, demand_N: float | None = None) -> None:
        self.probe = probe
        me = probe.node.get_fully_qualified_name()
        self.encode = cdr.EncoderWriter(me)
        self.pub = probe.publisher(ifc.ENCODER)
        self.demand_N = demand_N
        self.encode_demand = cdr.WrenchWriter(me)

    def run(self, seconds: float, theta: float = 10.0, bad_every: int = 0,
            bad=(math.nan, 0.0)) -> float:
        """Stream for ``seconds``; every ``bad_every``-th sample is ``bad`` instead; with a
        ``demand_N``, a valid demand every 20 ms as well."""
        k, start, last = 0, time.monotonic(), 0.0
        while time.monotonic() - start < seconds:
            if self.demand_N is not None and k % 20 == 0:
                self.probe.publisher(ifc.CLAMP_FORCE_DEMAND).publish(
                    self.encode_demand(time.time_ns(), self.demand_N))
            if bad_every and k % bad_every == bad_every - 1:
                self.probe.inject(ifc.ENCODER, self.encode(time.time_ns(), *bad))
            else:
                self.pub.publish(self.encode(time.time_ns(), theta, 0.0))
                last = time.monotonic()
            k += 1
            time.sleep(max(0.0, start + k * 1e-3 - time.monotonic()))
        return last


@pytest.fixture
def lone_controller(ros, tmp_path):
    """A realtime controller whose encoder and demand source is the probe."""
    probe = Probe((ifc.DIAGNOSTICS, ifc.MOTOR_VOLTAGE, ifc.PAD_MU_ESTIMATE,
                   ifc.CLAMP_FORCE_ESTIMATE))
    me = probe.node.get_fully_qualified_name()
    ctrl = NodeProcess('controller', 'ewb-controller', {
        'mode': 'realtime', 'encoder_timeout_s': 0.05, 'encoder_source': me,
        'demand_source': me, 'status_clear_s': 0.5}, tmp_path)
    enc = probe.publisher(ifc.ENCODER)
    dem = probe.publisher(ifc.CLAMP_FORCE_DEMAND)
    probe.wait_for(lambda: enc.get_subscription_count() > 0 and dem.get_subscription_count() > 0,
                   30, 'the controller')
    # The writers' side of the match is not the readers': the controller learns of the probe's
    # writers from their own announcements, which can come an announcement period later. What
    # it gets before then comes back from the history, and what is older than its stamp window
    # (1 s) is refused, so that a test's stream could go unanswered (CI, 2026-12-14: still
    # 'waiting for the encoder' after 0.55 s). Streamed until the controller answers, and on
    # until a status after that: its counters are the tests' baseline (a replay refused here is
    # not a test's refusal).
    stream = EncoderStream(probe)
    deadline = time.monotonic() + 30
    while probe.count(ifc.MOTOR_VOLTAGE) == 0:
        assert time.monotonic() < deadline, ('the controller never answered the probe',
                                             ctrl.log()[-2000:])
        stream.run(0.05)
    answered = time.monotonic()
    while not (after := [st for t, st in probe.statuses(CONTROLLER) if t > answered]):
        assert time.monotonic() < deadline, ('no status from the controller', ctrl.log()[-2000:])
        stream.run(0.05)
    base = {k: int(v) for k, v in status_values(after[-1]).items() if k.startswith('refused_')}
    yield probe, ctrl, base
    code = ctrl.stop()
    probe.close()
    assert code == 0, ctrl.log()[-2000:]


def test_encoder_silence_counts_from_the_last_valid_sample(lone_controller, report):
    """ERROR within the timeout plus one period after the last *valid* sample; refused samples
    (NaN) arriving meanwhile do not hide the silence; recovery is reported and clears."""
    probe, ctrl, base = lone_controller
    timeout, period = 0.05, 1e-3
    stream = EncoderStream(probe)
    # The silence counts from the controller's receipt of this sample, never before its
    # publication: the moment run() returns is up to a period later.
    last_valid = stream.run(0.3)
    # The plant "dies" into garbage: a NaN sample every 10 ms, no valid one.
    garbage_end = last_valid + 0.25
    enc = cdr.EncoderWriter(probe.node.get_fully_qualified_name())
    while time.monotonic() < garbage_end:
        probe.inject(ifc.ENCODER, enc(time.time_ns(), math.nan, 0.0))
        time.sleep(0.01)
    silent = [(t, st) for t, st in probe.statuses(CONTROLLER)
              if t > last_valid and st.message.startswith('encoder silent')]
    assert silent, messages_of(probe, CONTROLLER)[-5:]
    t_err, st_err = silent[0]
    assert st_err.level == b'\x02'                                      # ERROR
    silent_for = float(status_values(st_err)['silent_for_s'])
    latency = t_err - last_valid
    report(f'encoder silence (NaN samples every 10 ms meanwhile): ERROR after '
           f'{1e3 * silent_for:.2f} ms measured by the controller, {1e3 * latency:.1f} ms seen '
           f'by the probe (timeout {1e3 * timeout:.0f} ms, period {1e3 * period:.0f} ms)')
    # The node's own decision: past the timeout, by at most one period and the loop's wake-up
    # jitter (the lone controller here runs without SCHED_FIFO).
    assert timeout < silent_for <= timeout + period + 0.003
    # Seen from outside: the same, plus what DDS delivery to this probe can add when busy.
    assert timeout <= latency <= timeout + period + 0.010
    assert int(status_values(st_err)['refused_encoder']) - base['refused_encoder'] >= 1
    # No command is sent while silent: the plant's driver owns the safe state.
    n_volts = probe.count(ifc.MOTOR_VOLTAGE)
    time.sleep(0.1)
    assert probe.count(ifc.MOTOR_VOLTAGE) == n_volts
    stream.run(1.6)
    resumed = [t for t, st in probe.statuses(CONTROLLER)
               if t > t_err and 'encoder samples resumed' in st.message]
    assert resumed, messages_of(probe, CONTROLLER)[-5:]
    assert probe.count(ifc.MOTOR_VOLTAGE) > n_volts + 1000
    # ...and once the cause has been gone for status_clear_s (0.5 s), the status is OK again,
    # with the next 1 Hz status at the latest. Streamed until it comes: a status that came just
    # before the clear, and the next one a period later, left the 1.6 s above too short once
    # (a full run, 2026-12-15).
    def ok_after_clear() -> list[float]:
        return [t for t, st in probe.statuses(CONTROLLER)
                if st.level == b'\x00' and t > resumed[0] + 0.5]
    deadline = time.monotonic() + 3.0
    while not ok_after_clear() and time.monotonic() < deadline:
        stream.run(0.1)
    ok = ok_after_clear()
    assert ok and ok[0] < resumed[0] + 0.5 + 1.0 + 0.25, messages_of(probe, CONTROLLER)[-5:]
    ok, where = all_finite(probe, (ifc.MOTOR_VOLTAGE, ifc.PAD_MU_ESTIMATE))
    assert ok, where


def test_bad_demands_and_measurements_are_refused_named_and_keep_the_last_valid(
        lone_controller):
    probe, ctrl, base = lone_controller
    me = probe.node.get_fully_qualified_name()
    dem = cdr.WrenchWriter(me)
    stream = EncoderStream(probe, demand_N=15000.0)
    stream.run(0.2)
    for bad in (math.nan, math.inf, -100.0, 1.0e9):
        probe.inject(ifc.CLAMP_FORCE_DEMAND, dem(time.time_ns(), bad))
        stream.run(0.02)
    # Implausible measurements: 1e30 rad, 1e6 rad/s.
    stream.run(0.05, bad_every=5, bad=(1.0e30, 0.0))
    stream.run(0.05, bad_every=5, bad=(10.0, 1.0e6))
    stream.run(1.2)                      # the 1 Hz status carries the counters
    last = probe.statuses(CONTROLLER)[-1][1]
    values = status_values(last)
    assert int(values['refused_demand']) - base['refused_demand'] == 4
    assert int(values['refused_encoder']) - base['refused_encoder'] >= 18
    assert float(values['demand_N']) == 15000.0      # the last valid demand stays in force
    msgs = ' '.join(messages_of(probe, CONTROLLER))
    assert 'clamp_force_demand=nan' in msgs or 'clamp_force_demand=1000000000.0' in msgs
    # No estimate went to 1e30-scale values: the refused samples never reached the law.
    _, f_hat = series(probe, ifc.CLAMP_FORCE_ESTIMATE, lambda m: m.wrench.force.z)
    assert np.max(np.abs(f_hat)) < 1e6
    ok, where = all_finite(probe, (ifc.MOTOR_VOLTAGE, ifc.PAD_MU_ESTIMATE,
                                   ifc.CLAMP_FORCE_ESTIMATE))
    assert ok, where


def _play_clock(probe, qos, until_ms, played, what):
    """/clock every 5 ms up to ``until_ms``, then that time again at each poll until
    ``played()``: the player reads /clock best effort, and a writer can match its reader
    before the reader knows the writer, so a single pass can be lost (CI, 2026-12-14)."""
    pub = probe.node.create_publisher(ifc.Clock, ifc.CLOCK, qos)
    probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the player on /clock')
    time.sleep(0.3)
    for k in range(0, until_ms + 1, 5):             # the plant's /clock: every 5 ms
        pub.publish(cdr.encode_clock(k * 1_000_000))
        time.sleep(0.005)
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
        time.sleep(0.3)
        played = probe.count(ifc.CLAMP_FORCE_DEMAND) - before
        t0 = time.monotonic()
        code = demand.stop()
        stop_s = time.monotonic() - t0
    finally:
        demand.stop()
        probe.close()
    assert code == 0, demand.log()[-2000:]
    assert played <= 25                    # the lookahead's worth, not an hour of samples
    assert stop_s < 3.0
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
    from ewb_controller.demand_node import DemandConfig
    assert DemandConfig(lookahead_s=4.5, mode='realtime').lookahead_s == 4.5
    assert DemandConfig(lookahead_s=3.9).lookahead_s == 3.9        # 4901 samples: held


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


@pytest.mark.skipif(os.geteuid() != 0, reason='needs root (SCHED_FIFO)')
def test_realtime_demand_player_runs_under_sched_fifo_and_counts_the_samples_it_missed(
        ros, tmp_path):
    """Realtime: the controller times its demand out (an ERROR), so the player runs its threads
    under SCHED_FIFO as the loops do when asked; a player that could not run (SIGSTOP, 0.3 s
    at 100 Hz) sends no burst afterwards and counts what it did not send."""
    import os
    import signal
    probe = Probe((ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS))
    demand = NodeProcess('demand', 'ewb-demand', {'profile': 'step:1000', 'mode': 'realtime',
                                                  'rate_hz': 100.0, 'realtime_priority': 45},
                         tmp_path)
    try:
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 20, 30, 'samples')
        pid = demand.proc.pid
        tids = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
        policies = {tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                    for tid in tids}
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.3)
        before = probe.count(ifc.CLAMP_FORCE_DEMAND)
        os.kill(pid, signal.SIGCONT)
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= before + 20, 10,
                       'samples after the stop')
        probe.wait_for(lambda: int(status_values(probe.statuses(DEMAND)[-1][1]).get(
            'late_samples', 0)) > 0, 5, 'the count in a status')
        stamps = [ifc.stamp_to_s(m.header.stamp) for _, m in probe.messages(
            ifc.CLAMP_FORCE_DEMAND)]
        values = status_values(probe.statuses(DEMAND)[-1][1])
    finally:
        code = demand.stop()
        probe.close()
    assert code == 0, demand.log()[-2000:]
    assert policies[pid] == (os.SCHED_FIFO, 45)
    assert all(p[0] == os.SCHED_FIFO and 43 <= p[1] <= 44 for tid, p in policies.items()
               if tid != pid), policies
    # After the stop: one sample at once, then the grid again - no burst of the missed ones.
    gaps = np.diff(stamps)
    gap = float(gaps.max())
    assert gap >= 0.29
    resumed = int(np.argmax(gaps)) + 1
    t_resumed = stamps[resumed]
    assert sum(1 for s in stamps if t_resumed <= s < t_resumed + 0.05) <= 6
    assert np.all(np.diff(stamps[resumed + 1:resumed + 10]) > 0.005)
    # Counted: the 10 ms periods the gap spanned, but the one sent on waking up.
    assert abs(int(values['late_samples']) - (round(gap / 0.01) - 1)) <= 2, (gap, values)
    assert float(values['max_late_ms']) >= 1e3 * gap - 15.0, (gap, values)


ROOT = pytest.mark.skipif(os.geteuid() != 0, reason='needs root (SCHED_FIFO, PM QoS)')


@ROOT
def test_a_loop_holds_its_cpu_latency_request_while_it_runs(ros, tmp_path):
    """cpu_latency_us: the node holds the PM QoS request while it runs (lockstep too) and the
    kernel's bound is 0 meanwhile; by default (-1) nothing is asked."""
    plain = NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep'}, tmp_path)
    try:
        probe = Probe((ifc.DIAGNOSTICS,))
        probe.wait_for(lambda: probe.statuses(CONTROLLER), 30, 'the controller')
        probe.close()
        time.sleep(0.3)
        by_default = holds_cpu_latency_request(plain.proc.pid)
    finally:
        assert plain.stop() == 0, plain.log()[-2000:]
    node = NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep', 'cpu_latency_us': 0},
                       tmp_path)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not holds_cpu_latency_request(node.proc.pid):
            time.sleep(0.05)
        held = holds_cpu_latency_request(node.proc.pid)
        with open('/dev/cpu_dma_latency', 'rb') as f:
            bound_us = int.from_bytes(f.read(4), sys.byteorder, signed=True)
    finally:
        code = node.stop()
    assert code == 0, node.log()[-2000:]
    assert not by_default
    assert held and bound_us == 0


@ROOT
def test_a_realtime_player_faster_than_its_publishes_never_runs_busy(ros, tmp_path):
    """100 kHz asked under SCHED_FIFO: the player sleeps MIN_IDLE_S between samples, so it
    takes a fraction of a CPU (busy it would take all of one, above the recorder and every
    ordinary process) and counts the samples it could not send."""
    from ewb_controller.demand_node import MIN_IDLE_S
    probe = Probe((ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS))
    demand = NodeProcess('demand', 'ewb-demand', {'profile': 'step:1000', 'mode': 'realtime',
                                                  'rate_hz': 100000.0, 'realtime_priority': 45},
                         tmp_path)
    tick = os.sysconf('SC_CLK_TCK')

    def cpu_s() -> float:
        fields = stat_fields(demand.proc.pid)
        return (int(fields[11]) + int(fields[12])) / tick          # utime + stime
    try:
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 100, 30, 'samples')
        c0, t0, n0 = cpu_s(), time.monotonic(), probe.count(ifc.CLAMP_FORCE_DEMAND)
        time.sleep(2.0)
        share = (cpu_s() - c0) / (time.monotonic() - t0)
        rate = (probe.count(ifc.CLAMP_FORCE_DEMAND) - n0) / (time.monotonic() - t0)
        probe.wait_for(lambda: probe.statuses(DEMAND) and int(status_values(
            probe.statuses(DEMAND)[-1][1]).get('late_samples', 0)) > 10000, 10, 'the count')
    finally:
        code = demand.stop()
        probe.close()
    assert code == 0, demand.log()[-2000:]
    assert share < 0.5, share
    assert 0 < rate <= 1.0 / MIN_IDLE_S, rate
