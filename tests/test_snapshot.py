"""Snapshot recording and pause/resume: the ring, the trigger, the recorder.

* the ring and the trigger logic in plain Python (no rclpy), its byte bound exactly as it
  accounts its bytes (the memory a process shows over a long run is the long-run benchmark's);
* a lockstep loop with an encoder silence (NaN samples from the plant's own port): a snapshot
  recorder writes exactly one bag holding ``snapshot_s`` before and ``post_event_s`` after the
  controller's ERROR, byte-identical to a continuous recording over that window;
* the ~/snapshot service, pause/resume of the continuous mode, bad parameters.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from ewb_msgs_py import cdr, interface as ifc
from ewb_recorder.snapshot import (ENTRY_OVERHEAD_BYTES, LevelTrigger, SnapshotRing,
                                   Snapshotter, parse_levels)
from ros_support import (BIN, NodeProcess, Probe, ros_processes_of_this_session,
                         status_values)

MS = 1_000_000
S = 1_000_000_000
ENCODER = ifc.topic_in('', ifc.ENCODER)


# -- the ring and the trigger (plain Python) ----------------------------------------------------

@pytest.mark.parametrize('margin_s', (0.0, 0.5))
def test_the_ring_keeps_exactly_the_last_seconds(margin_s):
    ring = SnapshotRing(2.0, 1 << 30, margin_s)
    for k in range(5001):                         # 5 s at 1 kHz
        ring.append(k * MS, k * MS, '/t', b'x' * 50)
    kept = [e[0] for e in ring]
    first = 3000 - int(margin_s * 1000)           # [t_newest - 2 s - margin, t_newest]
    assert kept == [k * MS for k in range(first, 5001)]
    assert ring.bytes == len(kept) * (50 + ENTRY_OVERHEAD_BYTES)
    # An event at 4.5 s seen only now (its message taken after newer ones): with a margin of
    # at least the delay its 2 s are whole, without one they are not.
    late = [e[0] for e in ring.window(2500 * MS, 4500 * MS)]
    assert late[0] == (2500 if margin_s >= 0.5 else 3000) * MS


def test_the_byte_bound_is_hard_and_drops_the_oldest_first():
    bound = 64 * 1024
    ring = SnapshotRing(3600.0, bound)
    sizes = [(k * 37) % 300 + 1 for k in range(5000)]
    for k, n in enumerate(sizes):
        ring.append(k * MS, k * MS, '/t', bytes([k % 256]) * n)
        assert ring.bytes <= bound
    assert ring.peak_bytes <= bound
    kept = [e[0] // MS for e in ring]
    assert kept == list(range(kept[0], 5000))                 # a suffix, in order
    # ...and as long a suffix as fits: one more entry would not have.
    need = sum(sizes[i] + ENTRY_OVERHEAD_BYTES for i in range(kept[0] - 1, 5000))
    assert need > bound
    assert ring.evicted_for_bytes == kept[0]


@pytest.mark.parametrize('seconds, max_bytes, post, field', [
    (-1.0, 1000, 1.0, 'snapshot_s'), (0.0, 1000, 1.0, 'snapshot_s'),
    (float('nan'), 1000, 1.0, 'snapshot_s'), (1.0, 0, 1.0, 'snapshot_max_bytes'),
    (1.0, -5, 1.0, 'snapshot_max_bytes'), (1.0, 1000, -0.5, 'post_event_s')])
def test_bad_ring_parameters_are_refused_naming_the_field(seconds, max_bytes, post, field):
    with pytest.raises(ValueError, match=field):
        Snapshotter(seconds, max_bytes, post)


def test_a_status_triggers_when_it_rises_into_a_level_not_while_it_stays():
    trig = LevelTrigger(parse_levels('ERROR'), names=(), ignore={'/ewb_recorder'})
    seen = [trig.observe(name, level) for name, level in [
        ('/ewb_controller', 0), ('/ewb_controller', 2), ('/ewb_controller', 2),   # held: once
        ('/ewb_plant', 1), ('/ewb_plant', 2),                                      # WARN->ERROR
        ('/ewb_controller', 1), ('/ewb_controller', 2),                            # again
        ('/ewb_recorder', 2)]]                                                     # own: never
    assert seen == [False, True, False, False, True, False, True, False]
    only = LevelTrigger(parse_levels('WARN,ERROR'), names={'/fl/ewb_controller'})
    assert [only.observe(n, lv) for n, lv in [('/fr/ewb_controller', 2),
                                              ('/fl/ewb_controller', 1),
                                              ('/fl/ewb_controller', 2)]] == [False, True, False]
    with pytest.raises(ValueError, match='trigger_levels'):
        parse_levels('ERROR,BANANA')


def test_a_snapshot_holds_its_whole_window_and_later_events_join_it():
    snap = Snapshotter(1.0, 1 << 30, 0.5, margin_s=0.0)
    done = None
    for k in range(3000):
        t = k * MS
        snap.ring.append(t, t, '/t', b'p')
        if k == 2000:
            first = snap.event(t, 'ERROR /a: x')
        if k == 2300:
            assert snap.event(t, 'ERROR /b: y') is first            # joins, no second one
        done = snap.due(t)
        if done is not None:
            break
    assert k == 2500                                                 # due at event + 0.5 s
    assert done is first and done.causes == ['ERROR /a: x', 'ERROR /b: y']
    # [event - 1 s, event + 0.5 s]: 1.5 s of a 1 s ring, nothing missing, nothing extra.
    assert [e[0] for e in done.entries] == [k * MS for k in range(1000, 2501)]
    assert not done.truncated
    assert snap.pending is None and snap.due(10 * S) is None


def test_a_window_cut_by_the_byte_bound_is_reported_truncated():
    snap = Snapshotter(10.0, 100 * (10 + ENTRY_OVERHEAD_BYTES), 0.0, margin_s=0.0)
    for k in range(500):
        snap.ring.append(k * MS, k * MS, '/t', b'0123456789')
    snap.event(499 * MS, 'service call', trigger='service', post=False)
    done = snap.due(499 * MS)
    assert len(done.entries) == 100 and done.truncated


# -- the recorder node --------------------------------------------------------------------------

def _read_bag(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    from ewb_recorder.bag import read_raw
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, log_ns, data in read_raw(bag):
        out.setdefault(topic, []).append((log_ns, bytes(data)))
    return out


def _custom(bag: Path) -> dict[str, str]:
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return meta['custom_data']


def _contiguous_in(part: list[bytes], whole: list[bytes]) -> bool:
    if not part:
        return False
    try:
        i = whole.index(part[0])
    except ValueError:
        return False
    return whole[i:i + len(part)] == part


def _by_writer(diagnostics: list[tuple[int, bytes]]) -> dict[str, list[bytes]]:
    from rclpy.serialization import deserialize_message
    out: dict[str, list[bytes]] = {}
    for _, data in diagnostics:
        arr = deserialize_message(data, ifc.DiagnosticArray)
        out.setdefault(arr.status[0].name, []).append(data)
    return out


def _start(node, service: str) -> None:
    reply = _call(node, service)
    assert reply.success, reply.message


def _decoded(diagnostics: list[bytes]) -> list:
    from rclpy.serialization import deserialize_message
    return [deserialize_message(d, ifc.DiagnosticArray) for d in diagnostics]


def _hear_every_writer(probe, writers: dict[str, int], recorders: tuple[str, ...],
                       since: float = 0.0) -> bool:
    """Each of ``recorders`` reports (``writers:<topic>`` in a status received after
    ``since``, probe time) at least the given number of writers on each topic - counts known
    to the test, not the graph's (a writer the probe has not discovered yet, or a dead one not
    yet expired, would change those)."""
    from ewb_runtime.node import WRITERS_PREFIX
    for name in recorders:
        seen = [(t, st) for t, st in probe.statuses(name) if t > since]
        if not seen:
            return False
        values = status_values(seen[-1][1])
        if any(int(values.get(WRITERS_PREFIX + t, 0)) < n for t, n in writers.items()):
            return False
    return True


class _Recorder:
    """An ewb-recorder under its own node name (ewb-bringup runs the usual one)."""

    def __init__(self, name: str, log_dir: Path, params: dict[str, str]) -> None:
        args = [str(BIN / 'ewb-recorder'), '--ros-args', '--log-level', 'info',
                '-r', f'__node:={name}']
        for k, v in params.items():
            args += ['-p', f'{k}:={v}']
        self.log_path = log_dir / f'{name}.log'
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL,
                                     stdout=open(self.log_path, 'w'), stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def rss_bytes(self) -> int:
        for line in Path(f'/proc/{self.proc.pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
        return 0

    def stop(self) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        return self.proc.returncode


def test_encoder_silence_gives_one_snapshot_equal_to_the_recording(ros, tmp_path, report):
    """Acceptance: one snapshot bag holding snapshot_s before and post_event_s after the
    ERROR (by receive time), opened by rosbags and ewb-bag, byte-identical to the continuous
    recording of the same run over that window. A lockstep loop whose plant sends NaN encoder
    samples for 0.3 s of simulated time: the controller's encoder-silence ERROR is the only
    one it raises (no host stall can add one), and the recorders' triggers see it."""
    from rosbags.highlevel import AnyReader
    before_s, after_s = 1.0, 0.5
    snaps, bag = tmp_path / 'snapshots', tmp_path / 'continuous'
    probe = Probe((ifc.DIAGNOSTICS,))
    # The controller's ERROR is the injected fault's; the plant's fail-safe that follows it
    # (its commands stop meanwhile) is not what this recorder is asked to keep.
    rec = _Recorder('ewb_snapshot_recorder', tmp_path, {
        'output': str(snaps), 'mode': 'snapshot', 'snapshot_s': repr(before_s),
        'post_event_s': repr(after_s), 'trigger_names': '/ewb_controller'})
    cont = _Recorder('ewb_recorder', tmp_path, {'output': str(bag)})
    node = probe.node
    probe.wait_for(lambda: node.count_subscribers(ENCODER) >= 2, 30, 'the recorders')
    loop = [NodeProcess('plant', 'ewb-plant', {'duration_s': 4.0, 'autostart': False,
                                               'faults': 'nan-encoder@2+0.3'}, tmp_path),
            NodeProcess('controller', 'ewb-controller', {}, tmp_path),
            NodeProcess('demand', 'ewb-demand', {'profile': 'step:30000'}, tmp_path)]
    try:
        # Every topic's writer and readers discovered before the start (a reader matched
        # late gets the transient-local history at once, stamped with the late arrival).
        topics = [ifc.topic_in('', t) for t in ifc.CORNER_TOPICS if t != ifc.SUPPLY_VOLTAGE]
        probe.wait_for(lambda: all(node.count_publishers(t) >= 1
                                   and node.count_subscribers(t) >= 2 for t in topics),
                       60, 'the graph')
        # ... and matched from the recorders' side too: a reader learns of a writer from the
        # writer's own announcement, which can come an announcement period after the graph
        # shows both. /diagnostics is volatile: what comes before the match is never kept.
        # One writer per topic; on /diagnostics the three nodes' and both recorders' (each
        # hears its own).
        writers = {**{t: 1 for t in topics}, ifc.DIAGNOSTICS: 5}
        probe.wait_for(lambda: _hear_every_writer(probe, writers,
                                                  ('/ewb_snapshot_recorder', '/ewb_recorder')),
                       60, "the recorders' matches")
        _start(node, '/ewb_plant/start')
        probe.wait_for(lambda: any(st.message == 'finished'
                                   for _, st in probe.statuses('/ewb_plant')), 60, 'the end')
    finally:
        # The snapshot recorder writes a snapshot still collecting its post-event seconds when
        # it stops (marked incomplete): after its stop every snapshot is on disk.
        codes = [n.stop() for n in loop] + [rec.stop(), cont.stop()]
        probe.close()
    assert codes == [0] * 5, [n.log()[-1000:] for n in loop]
    from ewb_recorder.bag import read_messages
    statuses = [st for topic, _, _, arr in read_messages(bag) if topic == ifc.DIAGNOSTICS
                for st in arr.status]
    silences = [st for st in statuses
                if st.name == '/ewb_controller' and 'silent for' in st.message]
    assert silences and float(status_values(silences[0])['silent_for_s']) > 0.05
    # Exactly one snapshot, named for its cause, opened by rosbags and ewb-bag.
    made = sorted(snaps.iterdir())
    assert len(made) == 1, [_custom(m)['ewb_snapshot_cause'] for m in made]
    shot = made[0]
    assert shot.name.startswith('ewb_snapshot_') and shot.name.endswith('_error_ewb_controller')
    custom = _custom(shot)
    assert custom['ewb_snapshot_trigger'] == 'diagnostics'
    assert custom['ewb_snapshot_cause'].startswith('ERROR /ewb_controller: encoder of '
                                                   '/ewb_plant silent')
    assert custom['ewb_snapshot_truncated'] == 'false'
    event = int(custom['ewb_snapshot_event_ns'])
    info = subprocess.run([str(BIN / 'ewb-bag'), 'info', str(shot)], capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0 and ENCODER in info.stdout, info.stderr
    with AnyReader([shot]) as reader:
        n_rosbags = sum(1 for _ in reader.messages())
    got = _read_bag(shot)
    assert n_rosbags == sum(len(v) for v in got.values())
    # The window: within snapshot_s before the ERROR's arrival and post_event_s after it (by
    # receive time; how densely messages came is the machine's business).
    logs = sorted(t for msgs in got.values() for t, _ in msgs)
    assert event - before_s * S <= logs[0] and logs[-1] <= event + after_s * S
    # The silence is in it: NaN encoder samples, refused, stamped 2.0-2.3 s.
    from ewb_msgs_py import cdr as _cdr
    samples = [_cdr.decode_encoder(d) for _, d in got[ENCODER]]
    nan = [t for t, _, _, pos, _ in samples if pos and pos[0] != pos[0]]
    assert nan and 2.0 * S <= min(nan) and max(nan) < 2.3 * S
    # Byte-identical to the continuous recording of the same run, topic by topic, contiguous.
    whole = _read_bag(bag)
    for topic, msgs in got.items():
        if topic == ifc.DIAGNOSTICS:
            continue
        assert _contiguous_in([d for _, d in msgs], [d for _, d in whole[topic]]), topic
    # /diagnostics has a writer per node: two readers may interleave the writers differently,
    # each writer's own messages come in its order.
    part, full = _by_writer(got[ifc.DIAGNOSTICS]), _by_writer(whole[ifc.DIAGNOSTICS])
    assert {'/ewb_plant', '/ewb_controller', '/ewb_demand'} <= set(part)
    for name, msgs in part.items():
        if name in ('/ewb_snapshot_recorder', '/ewb_recorder'):
            # A recorder's own status reaches it through its own participant, serialized apart
            # from what the other readers get: the same message, other bytes in the CDR
            # padding (rclpy leaves stale memory there, see ewb_msgs_py.cdr). Equal as
            # messages.
            assert _contiguous_in(_decoded(msgs), _decoded(full[name])), name
        else:
            assert _contiguous_in(msgs, full[name]), name
    report(f'snapshot of an encoder silence (lockstep): {len(logs)} messages over '
           f'{(logs[-1] - logs[0]) * 1e-9:.3f} s ({before_s:g} s before, {after_s:g} s after '
           f'the ERROR), byte-identical to the continuous bag')
    assert ros_processes_of_this_session() == []


def _call(node, service: str, timeout: float = 30.0):
    import rclpy
    from std_srvs.srv import Trigger
    client = node.create_client(Trigger, service)
    assert client.wait_for_service(timeout_sec=timeout), service
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    assert future.done(), f'{service} did not answer'
    return future.result()


def _stream(pub, encode, start: int, n: int, rate_hz: float = 1000.0) -> list[bytes]:
    sent = []
    t0 = time.monotonic()
    for k in range(start, start + n):
        data = encode(k * MS, 0.25 * k, 0.0)
        pub.publish(data)
        sent.append(data)
        time.sleep(max(0.0, t0 + (k - start + 1) / rate_hz - time.monotonic()))
    return sent


def _latest(probe, since: float) -> dict[str, str]:
    seen = [st for t, st in probe.statuses('/ewb_recorder') if t > since]
    return status_values(seen[-1]) if seen else {}


def _recorded(probe, since: float = 0.0) -> int:
    probe.wait_for(lambda: ENCODER in _latest(probe, since), 30, "the recorder's count")
    return int(_latest(probe, since)[ENCODER])


def _until_recorded(probe, n: int, since: float = 0.0) -> None:
    probe.wait_for(lambda: int(_latest(probe, since).get(ENCODER, -1)) >= n, 30,
                   f'the recorder to have taken {n} samples')


def _until_paused(probe, n: int, since: float) -> None:
    probe.wait_for(lambda: int(_latest(probe, since).get('paused_messages', -1)) >= n, 30,
                   f'the recorder to have counted {n} samples while paused')


def test_service_snapshot_and_pause_resume(ros, tmp_path):
    import rclpy
    node = rclpy.create_node('ewb_test_snapshot_caller')
    encode = cdr.EncoderWriter('/ewb_test')
    probe = Probe((ENCODER, ifc.DIAGNOSTICS))  # the wire bytes as another reader sees them
    try:
        pub = probe.publisher(ENCODER)
        # Snapshot mode: ~/snapshot writes the last snapshot_s at once and names the bag.
        snaps = tmp_path / 'snaps'
        rec = NodeProcess('rec_snapshot', 'ewb-recorder', {
            'output': str(snaps), 'mode': 'snapshot', 'snapshot_s': 1.0,
            'topics': ENCODER}, tmp_path)
        probe.wait_for(lambda: pub.get_subscription_count() >= 2
                       and _hear_every_writer(probe, {ENCODER: 1}, ('/ewb_recorder',)), 30,
                       'the recorder')
        _stream(pub, encode, 0, 2500)
        _until_recorded(probe, 2500)
        reply = _call(node, '/ewb_recorder/snapshot')
        assert reply.success, reply.message
        shot = Path(reply.message)
        assert shot.parent == snaps and shot.name.endswith('_service_call_snapshot')
        assert _custom(shot)['ewb_snapshot_trigger'] == 'service'
        assert rec.stop() == 0, rec.log()[-2000:]
        got = _read_bag(shot)[ENCODER]
        wire = [d for _, d in probe.raw[ENCODER]]
        assert _contiguous_in([d for _, d in got], wire)
        assert got[-1][1] == wire[-1]                           # up to the call
        # The snapshot_s before the call, while messages came every millisecond.
        called = int(_custom(shot)['ewb_snapshot_event_ns'])
        assert called - S <= got[0][0] <= called - S + 5 * MS
        # Continuous mode: what arrives while paused is not in the bag, the rest is.
        bag = tmp_path / 'bag'
        started = time.monotonic()               # the first recorder had the same name
        rec = NodeProcess('rec_continuous', 'ewb-recorder', {
            'output': str(bag), 'topics': ENCODER}, tmp_path)
        probe.wait_for(lambda: pub.get_subscription_count() >= 2
                       and _hear_every_writer(probe, {ENCODER: 1}, ('/ewb_recorder',), started),
                       30, 'the recorder')
        reply = _call(node, '/ewb_recorder/snapshot')
        assert not reply.success and 'continuous' in reply.message
        # Each phase ends once the recorder has taken what was sent in it (its own count),
        # so that nothing still in flight crosses a pause or a resume.
        base = _recorded(probe, started)
        first = _stream(pub, encode, 10_000, 300)
        _until_recorded(probe, base + 300, started)
        assert _call(node, '/ewb_recorder/pause').message == 'paused'
        _stream(pub, encode, 20_000, 300)
        _until_paused(probe, 300, started)
        assert _call(node, '/ewb_recorder/resume').message == 'resumed'
        third = _stream(pub, encode, 30_000, 300)
        _until_recorded(probe, base + 600, started)
        assert rec.stop() == 0, rec.log()[-2000:]
        kept = [d for _, d in _read_bag(bag)[ENCODER]]
        wire = [d for _, d in probe.raw[ENCODER]]
        # Everything but the 300 sent while paused (the recorder, matching late, also got the
        # writer's transient-local history of the earlier stream).
        assert kept == wire[:-600] + wire[-300:]
        assert wire[-900] == first[0] and wire[-1] == third[-1]
        assert _custom(bag)['ewb_paused_messages'] == '300'
    finally:
        probe.close()
        node.destroy_node()
    assert ros_processes_of_this_session() == []


@pytest.mark.parametrize('param, value', [
    ('snapshot_s', '-1.0'), ('post_event_s', '-0.5'), ('snapshot_max_bytes', '0'),
    ('trigger_levels', 'BANANA'), ('mode', 'sometimes')])
def test_bad_snapshot_parameters_are_refused_with_one_line(tmp_path, param, value):
    r = subprocess.run([str(BIN / 'ewb-recorder'), '--ros-args', '--log-level', 'warn',
                        '-p', f'output:={tmp_path / "out"}', '-p', 'mode:=snapshot',
                        '-p', f'{param}:={value}'],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and param in lines[0] and value.strip('"') in lines[0], r.stderr
    assert 'Traceback' not in r.stderr
    assert not (tmp_path / 'out').exists()
