"""Recorder and bag tools: independent readers, completeness, crashes, bad paths.

Nothing here waits for time to pass: a test publishes, waits until its writers saw every sample
acknowledged (the recorder's reader holds it) or until the recorder's own status says it wrote
them, then acts. A recorder that stops takes what DDS already holds before it closes the bag.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ewb_msgs_py import interface as ifc
from ros_support import BIN, NodeProcess, Probe, ros_processes_of_this_session, status_values

pytestmark = pytest.mark.timeout(300)

# Bags hold resolved names: with no namespace, ewb/encoder is /ewb/encoder.
(ENCODER, CLAMP_FORCE, PAD_MU, PLANT_MOTOR, MOTOR_VOLTAGE, CLAMP_FORCE_DEMAND, PAD_MU_ESTIMATE,
 CLAMP_FORCE_ESTIMATE) = (ifc.topic_in('', t) for t in (
     ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PAD_MU, ifc.PLANT_MOTOR, ifc.MOTOR_VOLTAGE,
     ifc.CLAMP_FORCE_DEMAND, ifc.PAD_MU_ESTIMATE, ifc.CLAMP_FORCE_ESTIMATE))
DIAGNOSTICS = ifc.DIAGNOSTICS
SHARE = Path(sys.prefix) / 'share'


def msg_text(type_name: str) -> str:
    pkg, _, name = type_name.split('/')
    return (SHARE / pkg / 'msg' / f'{name}.msg').read_text()


def start_recorder(tmp_path, bag, **params):
    return NodeProcess('recorder', 'ewb-recorder', {'output': str(bag), **params}, tmp_path)


def wait_subscribed(pubs, timeout=30.0, readers=1):
    """Until each of ``pubs`` has matched ``readers`` readers. Count every reader the test
    has: with a probe listening too, one match may be the probe's, and a recorder matched
    after the burst gets it replayed from the writer's history meanwhile - stopped before the
    replay ended, it held 256 of 400 samples, or none (2 runs in 6)."""
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() >= readers for p in pubs):
        assert time.monotonic() < deadline, 'the recorder did not subscribe'
        time.sleep(0.05)


def wait_acked(pubs, timeout_s=60.0):
    """Until every reader matched by ``pubs`` acknowledged all they published."""
    from rclpy.duration import Duration
    for pub in pubs:
        assert pub.wait_for_all_acked(Duration(seconds=timeout_s)), f'{pub.topic_name}: unacked'


def wait_recorded(expected, timeout=60.0, name='/ewb_recorder'):
    """Until the recorder's own status reports at least ``expected[topic]`` messages recorded
    per topic (it publishes its counts once a second)."""
    probe = Probe((DIAGNOSTICS,))
    try:
        def done():
            return any(all(int(status_values(st).get(t, 0)) >= n for t, n in expected.items())
                       for _, st in probe.statuses(name))
        probe.wait_for(done, timeout, f'the recorder to report {expected}')
    finally:
        probe.close()


def publish_known_messages(probe_node, n_encoder=400, n_wrench=250, readers=1):
    """Publish distinct messages on two topics, all acknowledged by the recorder's readers
    (and the test's own, ``readers`` in all); returns the serialized bytes sent, per topic."""
    from rclpy.serialization import serialize_message
    pub_e = probe_node.create_publisher(ifc.JointState, ENCODER, ifc.CONTROL_QOS)
    pub_w = probe_node.create_publisher(ifc.WrenchStamped, CLAMP_FORCE, ifc.CONTROL_QOS)
    wait_subscribed((pub_e, pub_w), readers=readers)
    sent = {ENCODER: [], CLAMP_FORCE: []}
    for k in range(max(n_encoder, n_wrench)):
        if k < n_encoder:
            m = ifc.encoder_msg(1_000_000 * k + 7, 0.5 * k, -k / 3.0)
            pub_e.publish(m)
            sent[ENCODER].append(serialize_message(m))
        if k < n_wrench:
            m = ifc.wrench_msg(2_000_000 * k + 11, 100.0 * k, 0.35 * k)
            pub_w.publish(m)
            sent[CLAMP_FORCE].append(serialize_message(m))
    # The writers keep 5000 samples: none is overwritten before its reader has it.
    wait_acked((pub_e, pub_w))
    return sent


def test_bag_reads_back_in_rosbags_and_mcap_identically(ros, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    import rclpy
    bag = tmp_path / 'bag'
    rec = start_recorder(tmp_path, bag)
    # An independent subscriber taking the same wire bytes: what the bag must hold exactly
    # (the wire carries alignment padding that serialize_message does not reproduce).
    probe = Probe((ENCODER, CLAMP_FORCE))
    node = rclpy.create_node('ewb_test_publisher')
    try:
        sent = publish_known_messages(node, readers=2)   # the recorder and the probe
        # The recorder has written its own status into the bag too: it says so.
        wait_recorded({DIAGNOSTICS: 1})
        probe.wait_for(lambda: all(probe.count(t) == len(v) for t, v in sent.items()), 30,
                       "the probe's copy")
    finally:
        code = rec.stop()
        node.destroy_node()
        wire = {t: [b for _, b in probe.raw[t]] for t in sent}
        probe.close()
    assert code == 0, rec.log()[-2000:]
    # rosbags: an independent rosbag2 reader, through metadata.yaml.
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        raw = {t: [] for t in counts}
        for conn, _, data in reader.messages():
            raw[conn.topic].append(bytes(data))
            if conn.topic == CLAMP_FORCE and len(raw[conn.topic]) == 3:
                assert reader.deserialize(data, conn.msgtype).wrench.force.z == 200.0
            if conn.topic == DIAGNOSTICS:
                # The recorder's own 1 Hz status: the bag says how its recording went.
                arr = reader.deserialize(data, conn.msgtype)
                assert [st.name for st in arr.status] == ['/ewb_recorder']
    assert counts.pop(DIAGNOSTICS) >= 1
    raw.pop(DIAGNOSTICS)
    assert counts == {t: len(v) for t, v in sent.items()}
    assert raw == wire                                            # byte-identical payloads
    # mcap + mcap-ros2-support: schemas, encodings, decoding.
    with open(bag / 'ewb_0.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == 'ros2'
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
            text = schema.data.decode()
            assert text.startswith(msg_text(schema.name))
            assert f'MSG: std_msgs/Header\n{msg_text("std_msgs/msg/Header")}' in text
            assert f'MSG: builtin_interfaces/Time\n{msg_text("builtin_interfaces/msg/Time")}' \
                in text
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            # Discovery carries reliability and durability, not the history depth.
            assert qos[0]['reliability'] == 'reliable'
            assert qos[0]['durability'] == ('volatile' if channel.topic == DIAGNOSTICS
                                            else 'transient_local')
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        decoded = [(c.topic, m.publish_time, d) for _, c, m, d in reader.iter_decoded_messages()]
    enc = [d for topic, _, d in decoded if topic == ENCODER]
    assert [e.position[0] for e in enc] == [0.5 * k for k in range(len(sent[ENCODER]))]
    # publish time is the header stamp
    assert [p for t, p, _ in decoded if t == ENCODER][:3] == [7, 1_000_007, 2_000_007]
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == 650 + len([t for t, _, _ in decoded if t == DIAGNOSTICS])
    assert ros_processes_of_this_session() == []


def test_sigkill_leaves_the_completed_chunks_and_repair_recovers_them(ros, tmp_path, report):
    import rclpy
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    chunk = 16 * 1024
    # Just the published topics (not the recorder's own status): exact accounting.
    rec = start_recorder(tmp_path, bag, chunk_size_bytes=chunk,
                         topics=f'{ENCODER},{CLAMP_FORCE}')
    node = rclpy.create_node('ewb_test_publisher_kill')
    try:
        sent = publish_known_messages(node, n_encoder=3000, n_wrench=3000)
        wait_recorded({t: len(v) for t, v in sent.items()})   # all handed to the bag writer
        os.killpg(rec.proc.pid, signal.SIGKILL)
        rec.proc.wait(10)
    finally:
        node.destroy_node()
    n_sent = sum(len(v) for v in sent.values())
    assert not (bag / 'metadata.yaml').exists()
    r = subprocess.run([str(BIN / 'ewb-bag'), 'info', str(bag)], capture_output=True, text=True)
    assert r.returncode == 1 and 'repair' in r.stderr
    r = subprocess.run([str(BIN / 'ewb-bag'), 'repair', str(bag)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    recovered = int(r.stdout.split('recovered ')[1].split()[0])
    per_chunk = chunk // 60 + 1                  # a record is at least ~60 bytes here
    report(f'SIGKILL during recording: {recovered} of {n_sent} messages recovered '
           f'(chunk {chunk} B, at most ~{per_chunk} messages per chunk)')
    assert n_sent - per_chunk <= recovered <= n_sent
    with AnyReader([bag]) as reader:
        assert sum(c.msgcount for c in reader.connections) == recovered
        got = [reader.deserialize(d, c.msgtype).position[0] for c, _, d in reader.messages()
               if c.topic == ENCODER]
    assert got == [0.5 * k for k in range(len(got))]      # a prefix, nothing corrupted
    assert ros_processes_of_this_session() == []


def test_batched_takes_lose_nothing_and_log_the_reception_time(ros, tmp_path, report):
    """take_batch_s at its largest (20 ms): a burst far larger than one batch is recorded
    whole, and each message keeps the time DDS received it as its log time - never before it
    was sent. How far the log time lags the stamp is measured here, not judged: it is the
    host's scheduling (a log time taken at the take would lag ~10 ms on median)."""
    import statistics
    import rclpy
    from ewb_msgs_py import cdr
    from ewb_recorder.bag import read_raw
    bag = tmp_path / 'bag'
    rec = start_recorder(tmp_path, bag, take_batch_s=0.02, topics=ENCODER)
    node = rclpy.create_node('ewb_test_publisher_batch')
    pub = node.create_publisher(ifc.JointState, ENCODER, ifc.CONTROL_QOS)
    try:
        wait_subscribed((pub,))
        burst, paced = 3000, 1000
        for k in range(burst):
            pub.publish(ifc.encoder_msg(time.time_ns(), float(k), 0.0))
        wait_acked((pub,))
        t_next = time.monotonic()
        for k in range(paced):
            t_next += 0.002
            time.sleep(max(0.0, t_next - time.monotonic()))
            pub.publish(ifc.encoder_msg(time.time_ns(), float(burst + k), 0.0))
        wait_acked((pub,))
    finally:
        code = rec.stop()
        node.destroy_node()
    assert code == 0, rec.log()
    got = [(log_ns, cdr.decode_encoder(data)) for topic, log_ns, data in read_raw(bag)
           if topic == ENCODER]
    assert sorted(d[3][0] for _, d in got) == [float(k) for k in range(burst + paced)]
    assert all(log_ns >= d[0] for log_ns, d in got)          # received after it was sent
    lag_ms = [(log_ns - d[0]) * 1e-6 for log_ns, d in got if d[3][0] >= burst]
    report(f'take_batch_s=0.02: {burst} + {paced} messages all recorded; paced at 2 ms, '
           f'log time - stamp p50 {statistics.median(lag_ms):.2f} ms, '
           f'max {max(lag_ms):.1f} ms (host scheduling, not judged)')


def test_unwritable_or_existing_output_is_a_clear_error(tmp_path):
    for path in ('/proc/ewb_cannot_write_here', str(tmp_path)):
        r = subprocess.run([str(BIN / 'ewb-recorder'), '--ros-args', '-p', f'output:={path}'],
                           capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
        assert r.returncode != 0
        assert path in r.stderr + r.stdout


def test_recorded_run_gives_the_live_metrics_and_loses_nothing(tmp_path):
    """A 3 s lockstep run at 1 kHz, recorded and measured live: the bag gives the launcher's
    metrics exactly and holds every sample every node published."""
    bag = tmp_path / 'bag'
    r = subprocess.run([str(BIN / 'ewb-bringup'), '--duration', '3',
                        '--mu', '0.35', '--out', str(tmp_path / 'run'), '--record', str(bag)],
                       capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stdout + r.stderr
    live = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    timing = json.loads((tmp_path / 'run' / 'timing.json').read_text())
    m = subprocess.run([str(BIN / 'ewb-bag'), 'metrics', str(bag), '--json'],
                       capture_output=True, text=True, timeout=120)
    assert m.returncode == 0, m.stderr
    assert json.loads(m.stdout) == live
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    # Nothing lost (the encoder also carries the plant's end-of-run marker).
    assert counts[ENCODER] == timing['published'] + 1
    for topic in (CLAMP_FORCE, PAD_MU, PLANT_MOTOR):
        assert counts[topic] == timing['published'], topic
    assert timing['published'] == 3001                      # t = 0 to 3 s
    # The controller's side, against its own final counters (the bag holds its last status:
    # ewb-bringup stops the recorder last).
    from ewb_recorder.bag import read_messages
    final = [{kv.key: kv.value for kv in st.values}
             for topic, _, _, arr in read_messages(bag) if topic == DIAGNOSTICS
             for st in arr.status if st.name == '/ewb_controller' and st.message == 'stopped']
    assert len(final) == 1, "the controller's final status is not in the bag"
    assert counts[MOTOR_VOLTAGE] == int(final[0]['published_voltage']) == 3001
    assert counts[PAD_MU_ESTIMATE] == counts[CLAMP_FORCE_ESTIMATE] == int(
        final[0]['published_estimates'])
    info = subprocess.run([str(BIN / 'ewb-bag'), 'info', str(bag)], capture_output=True,
                          text=True)
    assert info.returncode == 0 and ENCODER in info.stdout
    out = tmp_path / 'csv'
    ex = subprocess.run([str(BIN / 'ewb-bag'), 'export', str(bag), '--csv', str(out)],
                        capture_output=True, text=True, timeout=120)
    assert ex.returncode == 0, ex.stderr
    rows = (out / 'ewb__encoder.csv').read_text().splitlines()
    assert len(rows) == counts[ENCODER] + 1 and 'position[0]' in rows[0]
    p = subprocess.run([str(BIN / 'ewb-bag'), 'plot', str(bag), '-o', str(tmp_path / 'p.png')],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and (tmp_path / 'p.png').stat().st_size > 10_000
    assert ros_processes_of_this_session() == []


def test_split_by_size_gives_complete_files_read_as_one_bag(ros, tmp_path):
    import rclpy
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    rec = start_recorder(tmp_path, bag, chunk_size_bytes=4096, split_size_bytes=20000)
    node = rclpy.create_node('ewb_test_publisher_split')
    try:
        sent = publish_known_messages(node, n_encoder=1500, n_wrench=1500)
    finally:
        code = rec.stop()
        node.destroy_node()
    assert code == 0, rec.log()[-2000:]
    files = sorted(bag.glob('ewb_*.mcap'))
    assert len(files) >= 3
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert sorted(meta['relative_file_paths']) == sorted(f.name for f in files)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts[ENCODER] + counts[CLAMP_FORCE] == 3000
    assert sum(f['message_count'] for f in meta['files']) == sum(counts.values())
    for f in files:
        with open(f, 'rb') as fh:
            assert make_reader(fh).get_summary() is not None        # each file is complete
    with AnyReader([bag]) as reader:
        values = [reader.deserialize(d, c.msgtype).position[0]
                  for c, _, d in reader.messages() if c.topic == ENCODER]
    assert values == [0.5 * k for k in range(len(sent[ENCODER]))]


def test_topic_regex_records_any_matching_topic_that_appears_later(ros, tmp_path):
    """topic_regex: topics of any installed type, discovered after the recorder started."""
    import rclpy
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import Temperature
    from std_msgs.msg import String
    bag = tmp_path / 'bag'
    rec = start_recorder(tmp_path, bag, topic_regex='^/(bench/|ewb/clamp_force$)',
                         discovery_period_s=0.2)
    node = rclpy.create_node('ewb_test_publisher_regex')
    try:
        # The recorder is up (its status says so) and has found nothing to record yet.
        wait_recorded({})
        pubs = {'/bench/pad_temperature': node.create_publisher(Temperature,
                                                                '/bench/pad_temperature', 10),
                '/bench/note': node.create_publisher(String, '/bench/note', 10),
                CLAMP_FORCE: node.create_publisher(ifc.WrenchStamped, CLAMP_FORCE,
                                                       ifc.CONTROL_QOS),
                ENCODER: node.create_publisher(ifc.JointState, ENCODER,
                                                   ifc.CONTROL_QOS)}      # does not match
        wait_subscribed([p for t, p in pubs.items() if t != ENCODER])
        assert pubs[ENCODER].get_subscription_count() == 0
        for k in range(100):
            msgs = {'/bench/pad_temperature': Temperature(temperature=20.0 + k),
                    '/bench/note': String(data=f'note {k}'),
                    CLAMP_FORCE: ifc.wrench_msg(1_000_000 * k + 5, 10.0 * k, 0.0),
                    ENCODER: ifc.encoder_msg(1_000_000 * k, 0.1, 0.0)}
            msgs['/bench/pad_temperature'].header.stamp.sec = 1000 + k
            for t, m in msgs.items():
                pubs[t].publish(m)
            if k % 10 == 9:
                wait_acked(pubs.values())    # the bench topics' writers keep only 10 samples
    finally:
        code = rec.stop()
        node.destroy_node()
    assert code == 0, rec.log()[-2000:]
    got: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for c, log_ns, data in reader.messages():
            got.setdefault(c.topic, []).append((log_ns, bytes(data)))
    assert types == {'/bench/pad_temperature': 'sensor_msgs/msg/Temperature',
                     '/bench/note': 'std_msgs/msg/String',
                     CLAMP_FORCE: 'geometry_msgs/msg/WrenchStamped'}
    assert [len(got[t]) for t in types] == [100, 100, 100]
    from rclpy.serialization import deserialize_message
    # Content, not bytes: the wire pads differently from serialize_message (bytes: see above).
    assert [deserialize_message(d, String).data for _, d in got['/bench/note']] == [
        f'note {k}' for k in range(100)]
    assert [deserialize_message(d, Temperature).temperature
            for _, d in got['/bench/pad_temperature']] == [20.0 + k for k in range(100)]
    assert [deserialize_message(d, ifc.WrenchStamped).wrench.force.z
            for _, d in got[CLAMP_FORCE]] == [10.0 * k for k in range(100)]
    from mcap.reader import make_reader
    from ewb_recorder.bag import mcap_files
    with open(mcap_files(bag)[0], 'rb') as f:
        times = {}
        for _, channel, message in make_reader(f).iter_messages():
            times.setdefault(channel.topic, []).append((message.log_time, message.publish_time))
    # Publish time: the header stamp where the type has one, the receive time where it has not.
    assert [p for _, p in times['/bench/pad_temperature']] == [
        (1000 + k) * 1_000_000_000 for k in range(100)]
    assert all(p == log for log, p in times['/bench/note'])
    assert ros_processes_of_this_session() == []


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs: a disk that fills up within seconds (root and mount(2) needed)."""
    mnt = tmp_path / 'small_disk'
    mnt.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {r.stderr.strip()}')
    try:
        yield mnt
    finally:
        subprocess.run(['umount', '-l', str(mnt)], check=False)


def test_a_full_disk_is_an_error_naming_the_bag_and_what_was_written_is_kept(
        ros, tmp_path, small_disk, report):
    import shutil
    import rclpy
    from rosbags.highlevel import AnyReader
    from rclpy.serialization import serialize_message
    bag = small_disk / 'bag'
    chunk = 16 * 1024
    probe = Probe((DIAGNOSTICS,))
    rec = start_recorder(tmp_path, bag, chunk_size_bytes=chunk, compression='none',
                         min_free_bytes=4 * chunk, warn_free_bytes=1 << 20,
                         topics=ENCODER)
    node = rclpy.create_node('ewb_test_publisher_full')
    pub = node.create_publisher(ifc.JointState, ENCODER, ifc.CONTROL_QOS)
    payload = None
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        # 256 KiB free is below warn_free_bytes: a WARN comes before anything is written.
        probe.wait_for(lambda: any(st.level == b'\x01'
                                   for _, st in probe.statuses('/ewb_recorder')),
                       10, 'the low-space WARN')
        k = 0
        # 256 KiB hold ~2000 of these; publish until the recorder gives up.
        while rec.alive() and k < 20000:
            m = ifc.encoder_msg(1_000_000 * k, 0.5 * k, 0.0)
            pub.publish(m)
            payload = payload or len(serialize_message(m))
            k += 1
            if k % 20 == 0:
                time.sleep(0.002)
        rec.proc.wait(30)
        probe.wait_for(lambda: any(st.level == b'\x02'
                                   for _, st in probe.statuses('/ewb_recorder')),
                       10, 'the ERROR on /diagnostics')
    finally:
        node.destroy_node()
        probe.close()
    assert rec.proc.returncode == 1
    log = rec.log()
    assert str(bag) in log and 'No space left on device' in log and 'ewb-bag repair' in log
    levels = [st.level for _, st in probe.statuses('/ewb_recorder')]
    assert b'\x01' in levels and levels.index(b'\x01') < levels.index(b'\x02')   # WARN first
    error = next(st for _, st in probe.statuses('/ewb_recorder') if st.level == b'\x02')
    assert str(bag) in error.message and 'No space left' in error.message
    # Everything on the full disk up to the last completed chunk comes back.
    on_disk = sum(f.stat().st_size for f in bag.iterdir())
    copy = tmp_path / 'rescued'
    shutil.copytree(bag, copy)
    r = subprocess.run([str(BIN / 'ewb-bag'), 'repair', str(copy)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    recovered = int(r.stdout.split('recovered ')[1].split()[0])
    # On disk per message: its Message record (31 bytes + payload) and its MessageIndex entry
    # after the chunk (16 bytes); compression is off, so this is exact.
    record = payload + 31 + 16
    report(f'full disk (256 KiB tmpfs): exit 1 after {k} messages sent, {on_disk} bytes on '
           f'disk, {recovered} messages recovered by repair ({recovered * record} bytes)')
    # Lost: the chunk being written when the disk filled (header and schema records: < 4 KiB).
    assert recovered * record >= on_disk - 1.25 * chunk - 4096
    with AnyReader([copy]) as reader:
        got = [reader.deserialize(d, c.msgtype).position[0] for c, _, d in reader.messages()]
    assert got == [0.5 * i for i in range(recovered)]        # a prefix, in order, intact
    assert ros_processes_of_this_session() == []


def test_too_little_free_space_is_refused_at_start(tmp_path, small_disk):
    r = subprocess.run([str(BIN / 'ewb-recorder'), '--ros-args', '-p',
                        f'output:={small_disk / "bag"}', '-p', 'min_free_bytes:=1048576'],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 1
    assert str(small_disk / 'bag') in r.stderr and '1048576 needed' in r.stderr
    assert not (small_disk / 'bag').exists()
