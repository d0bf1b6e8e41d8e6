"""Benchmark (not a test): the recorder's lossless throughput, and what the live view costs the
realtime loop; every figure beside a baseline measured in the same run, on the same machine.

Rows (``out/bench/recorder.json``):

* **recorder, best lossless rate** against the **bare mcap writer** (``mcap.writer.Writer``
  alone, in this process, the same serialized encoder messages, zstd chunks) and against the
  **bare DDS subscriber** (the suite's take loop in its own process, taking and discarding):
  the recorder in its own process records encoder messages that this process publishes as
  pre-serialized CDR (``publish(bytes)``) at increasing rates, 2 s each; a rate counts when
  every message reached the bag (the subscriber: when it took every message).
* **per-stage costs** of a message: the publish (CPU of this process per message), the
  recorder's and the bare subscriber's CPU per message (``/proc``, all threads), and the bag's
  writing path alone in this process (``BagWriter.write``), beside ``mcap.writer.Writer``.
* **live view**: the realtime closed loop at 1 kHz (``ewb-bringup --mode realtime``), late
  periods with and without ``ewb-live`` (a WebSocket client subscribed to every topic), runs
  alternated; the spread of the runs without it is the noise.

Where the time goes (py-spy on the recorder, per-process CPU from /proc, this file's stage
rows; 2 cores, Fast DDS over shared memory; figures of one quiet run, 2026-12-14):

* Before (the earlier recorder): at 40 k msg/s py-spy put ~45 % of the recorder's busy
  samples in ``take_message``, ~10 % in the wait and ~45 % in the bag:
  ``mcap.writer.Writer.add_message`` (a Message object, statistics through name-mangled
  attributes, the record written field by field: 4.1 us) under ``BagWriter.write`` (a split
  check and per-file bookkeeping per message: 6.0 us in all, 165 k msg/s in this process), and
  three writes - three fsyncs - per chunk, in the thread that takes. The old benchmark's
  publisher sent ``JointState`` objects (rclpy converts each to C) with one sleep per message
  and could not itself pass ~36 k msg/s with a reader matched: the earlier 35.6 k "best lossless"
  was the publisher's ceiling as much as the recorder's.
* Changed: ``BagWriter`` writes through its own chunked MCAP writer
  (``ewb_recorder.bag._ChunkedMcap``: one ``struct`` call per message into the open chunk;
  the chunk and its indexes in one write and one fsync, compressed and written on a writer
  thread so that an fsync never stalls the take - at 60 k msg/s a reader that stops for
  ~8 ms overflows its shared-memory port and the samples come again only seconds later, on
  the writer's heartbeat): 1.03 us per message in this process, 3.3x faster than the bare
  mcap writer (3.37 us). The handlers are closures made once per topic. The publisher here
  publishes pre-serialized bytes, a batch per millisecond.
* What is left is the transport. Per message: the publish costs 10-15 us of CPU with a reader
  matched (2.1 us with none: the rest is delivering into the reader's shared-memory port and
  waking it), a bare take loop that drops the bytes 8-10 us, the recorder 11-15 us. At 40 k
  msg/s the recorder's main thread is mostly waiting; of its busy samples the take is the
  largest part, the handler and ``BagWriter.write`` under a tenth, the writer thread's
  compression and fsync about a tenth. Results of that run: bare subscriber lossless up to
  80 k msg/s (0.27 of the bare writer; at 100 k the publisher itself falls to ~56 k/s and
  the reader overflows), recorder lossless up to 56 k msg/s (0.19 of the bare writer, 0.70 of
  the bare subscriber; 1.6x the earlier figure), lost at 80 k where publisher and recorder
  together need both cores. (A later run, with other sessions busy on the machine: the
  publisher itself stopped near 40 k msg/s, and recorder and bare subscriber were both
  lossless up to it - 0.14 of the bare writer, 1.0 of the bare subscriber.) Even a reader
  that does nothing with the messages stays below
  0.3 of the bare writer through this transport on two cores, so the 0.3x target is not met;
  ``ratio_recorder_to_bare_subscriber`` is the figure of the recorder's own overhead.
* Later (2026-12-14, the recorder takes in 2 ms batches, ``take_batch_s``): at 60 k msg/s the
  recorder's CPU per message fell from 9.7-10.2 to 7.7-8.7 us (3 runs each, alternated; one
  of the three unbatched runs lost messages, no batched one); at 80 k both lose, the
  publisher itself sending only 43-59 k/s with the recorder matched (20 us of its CPU per
  message against 9 us with the bare subscriber). That run's bare subscriber was lossless up
  to 98 k msg/s, 0.35 of the bare writer: so a reader can pass 0.3 here, and the recorder's
  gap is its own CPU per message once the two cores are shared with the publisher (14-17 us
  at 80-100 k against the bare subscriber's 7: its writer thread, the handler, contention).
  Recorder lossless up to 40-60 k msg/s: 0.15-0.19 of the bare writer. Not met.
* Found next (2026-12-14): the loss was not the recorder's CPU but the transport's queue. Under
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps builds its own shared-memory
  transport, whose port (the reader's queue of sample descriptors) holds 512 samples: ~7 ms
  at 80 k msg/s. Once the reader's receive thread is not run for that long, samples are lost,
  each is repaired from the writer's history, the repairs cost both ends 2-3x the CPU per
  sample (per thread from ``/proc``: the reader's ``dds.shm`` thread 14-16 us per message
  instead of 5, the publisher's main thread 17-19 instead of 9-12, a repair thread appears)
  and the pair does not recover within the run: the recorder kept 40-60 % at 60 k msg/s in
  3 of 3 runs, a bare subscriber collapsed too in 1 of 2. The same pair built by the suite
  with a port of 8192 samples (``ewb_runtime/fastdds_localhost_profile.xml``, see
  ``ewb_runtime/middleware.py``): at 80 k msg/s asked 0 losses in 4 runs against 2 of 2 with
  rmw's pair, each in a domain of its own; the segment size (512 KiB or 2 MiB) made no
  difference, a 512-sample port with a 2 MiB segment lost in 1 of 2. In this bench since:
  recorder and bare subscriber lossless at every rate up to the top of the grid, 100 k msg/s
  asked (the publisher reached 95-100 k/s), recorder 0.32 of the bare writer, its CPU 6.5-8
  us per message; see the README's performance table for the runs.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

BIN = Path(sys.executable).parent
OUT = Path(__file__).resolve().parents[1] / 'out' / 'bench'
RATES = (10_000, 20_000, 40_000, 60_000, 80_000, 90_000, 100_000)
SECONDS = 2.0
LIVE_RUN_S = 10.0
LIVE_REPEATS = 3

#: A bare subscriber: the suite's take loop, every message taken and dropped; prints the count.
BARE_SUBSCRIBER = textwrap.dedent("""
    import signal, sys, rclpy
    from ewb_msgs_py import interface as ifc
    from ewb_runtime.take_loop import TakeLoop
    rclpy.init()
    node = rclpy.create_node('bench_bare_subscriber')
    loop = TakeLoop(node)
    n = [0]
    def on_message(data, info):
        n[0] += 1
    loop.subscribe(ifc.JointState, ifc.ENCODER, ifc.CONTROL_QOS, on_message)
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    while not stop:
        loop.spin_once(0.1)
    print(n[0], flush=True)
""")


def _cpu_s(pid: int) -> float:
    """User+system CPU seconds of every thread of ``pid``."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _payloads(n: int) -> list[bytes]:
    from ewb_msgs_py import cdr
    enc = cdr.EncoderWriter('/bench_publisher')
    return [enc(k * 1000, float(k), 1.0) for k in range(n)]


def _publish(pub, data: list[bytes], rate: int) -> tuple[float, float]:
    """Publish ``data`` at ``rate`` (a batch per millisecond); (elapsed s, CPU s of this
    process)."""
    batch = max(1, rate // 1000)
    c0, t0 = _cpu_s(os.getpid()), time.monotonic()
    for k in range(0, len(data), batch):
        for d in data[k:k + batch]:
            pub.publish(d)
        wait = t0 + (k + batch) / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    return time.monotonic() - t0, _cpu_s(os.getpid()) - c0


def _matched_publisher(node, tag: str):
    from ewb_msgs_py import interface as ifc
    pub = node.create_publisher(ifc.JointState, ifc.ENCODER, ifc.CONTROL_QOS)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    return pub


def record_at(node, rate: int, work: Path) -> dict:
    from ewb_msgs_py import interface as ifc
    bag = work / f'bag_{rate}'
    rec = subprocess.Popen([str(BIN / 'ewb-recorder'), '--ros-args', '--log-level', 'warn',
                            '-p', f'output:={bag}', '-p', f'topics:={ifc.ENCODER}'],
                           stdin=subprocess.DEVNULL, start_new_session=True)
    pub = _matched_publisher(node, 'recorder')
    data = _payloads(int(rate * SECONDS))
    c0 = _cpu_s(rec.pid)
    elapsed, pub_cpu = _publish(pub, data, rate)
    time.sleep(1.0)
    rec_cpu = _cpu_s(rec.pid) - c0
    os.killpg(rec.pid, signal.SIGINT)
    rec.wait(60)
    node.destroy_publisher(pub)
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    recorded = sum(t['message_count'] for t in meta['topics_with_message_count']
                   if t['topic_metadata']['name'] == ifc.topic_in('', ifc.ENCODER))
    n = len(data)
    return {'rate_asked': rate, 'sent': n, 'recorded': recorded, 'lossless': recorded == n,
            'achieved_msgs_per_s': n / elapsed, 'publisher_cpu_us_per_msg': 1e6 * pub_cpu / n,
            'recorder_cpu_us_per_msg': 1e6 * rec_cpu / n}


def subscribe_at(node, rate: int, work: Path) -> dict:
    script = work / 'bare_subscriber.py'
    script.write_text(BARE_SUBSCRIBER)
    sub = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.DEVNULL,
                           stdout=subprocess.PIPE, text=True, start_new_session=True)
    pub = _matched_publisher(node, 'bare')
    data = _payloads(int(rate * SECONDS))
    c0 = _cpu_s(sub.pid)
    elapsed, pub_cpu = _publish(pub, data, rate)
    time.sleep(1.0)
    sub_cpu = _cpu_s(sub.pid) - c0
    os.killpg(sub.pid, signal.SIGINT)
    taken = int(sub.communicate(timeout=60)[0].split()[-1])
    node.destroy_publisher(pub)
    n = len(data)
    return {'rate_asked': rate, 'sent': n, 'taken': taken, 'lossless': taken == n,
            'achieved_msgs_per_s': n / elapsed, 'publisher_cpu_us_per_msg': 1e6 * pub_cpu / n,
            'subscriber_cpu_us_per_msg': 1e6 * sub_cpu / n}


def unmatched_publish_us(node, n: int = 100_000) -> float:
    from ewb_msgs_py import interface as ifc
    pub = node.create_publisher(ifc.JointState, '/bench/nobody_listens', ifc.CONTROL_QOS)
    data = _payloads(n)
    t0 = time.perf_counter()
    for d in data:
        pub.publish(d)
    dt = time.perf_counter() - t0
    node.destroy_publisher(pub)
    return 1e6 * dt / n


def bare_mcap(n: int = 200_000) -> dict:
    from mcap.writer import CompressionType, Writer
    from ewb_msgs_py import interface as ifc
    from ewb_recorder.bag import message_definition
    data = _payloads(n)
    text, _ = message_definition(ifc.EWB_TOPICS[ifc.ENCODER])
    buf = io.BytesIO()
    t0 = time.perf_counter()
    w = Writer(buf, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
    w.start(profile='ros2', library='bench')
    sid = w.register_schema(ifc.EWB_TOPICS[ifc.ENCODER], 'ros2msg', text.encode())
    cid = w.register_channel(ifc.ENCODER, 'cdr', sid)
    for k, d in enumerate(data):
        w.add_message(cid, log_time=k, data=d, publish_time=k, sequence=k)
    w.finish()
    dt = time.perf_counter() - t0
    return {'messages': n, 'msgs_per_s': n / dt, 'us_per_msg': 1e6 * dt / n,
            'payload_MB_per_s': sum(map(len, data)) / dt / 1e6}


def bag_writer(work: Path, n: int = 200_000) -> dict:
    """The recorder's writing path alone: BagWriter.write with the stamp read, zstd, fsync."""
    from ewb_msgs_py import interface as ifc
    from ewb_recorder.bag import BagWriter, stamp_of_cdr
    data = _payloads(n)
    topic = ifc.topic_in('', ifc.ENCODER)
    w = BagWriter(work / 'bag_writer_only')
    w.add_topic(topic, ifc.EWB_TOPICS[ifc.ENCODER], [])
    write = w.write
    t0 = time.perf_counter()
    for k, d in enumerate(data):
        write(topic, d, k, stamp_of_cdr(d))
    w.close()
    dt = time.perf_counter() - t0
    return {'messages': n, 'msgs_per_s': n / dt, 'us_per_msg': 1e6 * dt / n}


def best(runs: list[dict]) -> float | None:
    ok = [r['achieved_msgs_per_s'] for r in runs if r['lossless']]
    return max(ok) if ok else None


# -- the live view ------------------------------------------------------------------------------

def _client(port: int, stop: threading.Event, got: list[int]) -> None:
    """Subscribe to every advertised channel and count what arrives until ``stop``."""
    from websockets.sync.client import connect
    deadline = time.monotonic() + 60
    ws = None
    while ws is None and not stop.is_set() and time.monotonic() < deadline:
        try:
            ws = connect(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'],
                         open_timeout=2, max_size=None)
        except OSError:
            time.sleep(0.05)
    if ws is None:
        return
    with ws:
        sid = 0
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - the server stopped
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get('op') == 'advertise':
                    subs = []
                    for ch in msg['channels']:
                        sid += 1
                        subs.append({'id': sid, 'channelId': ch['id']})
                    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
            elif frame[0] == 0x01:
                got[0] += 1


def realtime_run(live: bool, work: Path, index: int) -> dict:
    import socket
    out = work / f'rt_{"live" if live else "plain"}_{index}'
    args = [str(BIN / 'ewb-bringup'), '--mode', 'realtime', '--mu', '0.35', '--duration',
            str(LIVE_RUN_S), '--out', str(out)]
    stop, got, thread = threading.Event(), [0], None
    if live:
        with socket.socket() as s:
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        args += ['--live', str(port)]
        thread = threading.Thread(target=_client, args=(port, stop, got), daemon=True)
        thread.start()
    r = subprocess.run(args, capture_output=True, text=True, timeout=300,
                       stdin=subprocess.DEVNULL)
    stop.set()
    if thread is not None:
        thread.join(10)
    timing = json.loads((out / 'timing.json').read_text()) if (out / 'timing.json').is_file() \
        else {}
    return {'live': live, 'exit_code': r.returncode, 'late': timing.get('late'),
            'steps': timing.get('steps'), 'late_share': timing.get('late_share'),
            'messages_to_the_client': got[0] if live else None}


def live_rows(work: Path) -> dict:
    runs = []
    for i in range(LIVE_REPEATS):
        runs.append(realtime_run(False, work, i))
        runs.append(realtime_run(True, work, i))
    plain = [r['late_share'] for r in runs if not r['live'] and r['late_share'] is not None]
    live = [r['late_share'] for r in runs if r['live'] and r['late_share'] is not None]
    mean = lambda xs: sum(xs) / len(xs) if xs else None  # noqa: E731
    noise = max(plain) - min(plain) if len(plain) > 1 else None
    diff = (mean(live) - mean(plain)) if plain and live else None
    return {'runs': runs, 'late_share_without_live': mean(plain),
            'late_share_with_live': mean(live), 'difference': diff,
            'noise_between_runs_without_live': noise,
            'within_noise': diff is not None and noise is not None and abs(diff) <= noise}


def main() -> int:
    # The nodes' middleware settings, for this process's participants too.
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    import rclpy
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    OUT.mkdir(parents=True, exist_ok=True)
    only = set(sys.argv[1:])          # 'throughput' and/or 'live'; nothing: both
    path = OUT / 'recorder.json'
    # A partial run updates its own section and keeps the other one's last figures.
    report: dict = json.loads(path.read_text()) if only and path.is_file() else {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if not only or 'throughput' in only:
            rclpy.init()
            node = rclpy.create_node('bench_recorder_publisher')
            bare_sub = [subscribe_at(node, r, work) for r in RATES]
            recorder = [record_at(node, r, work) for r in RATES]
            unmatched = unmatched_publish_us(node)
            node.destroy_node()
            rclpy.shutdown()
            base = bare_mcap()
            writer = bag_writer(work)
            rec_best, sub_best = best(recorder), best(bare_sub)
            report['throughput'] = {
                'recorder_runs': recorder, 'bare_subscriber_runs': bare_sub,
                'bare_mcap_writer': base, 'bag_writer_alone': writer,
                'unmatched_publish_us_per_msg': unmatched,
                'recorder_best_lossless_msgs_per_s': rec_best,
                'bare_subscriber_best_lossless_msgs_per_s': sub_best,
                'ratio_recorder_to_bare_writer': rec_best and rec_best / base['msgs_per_s'],
                'ratio_recorder_to_bare_subscriber': rec_best and sub_best
                and rec_best / sub_best,
                'target_ratio_to_bare_writer': 0.3}
        if not only or 'live' in only:
            report['live_view'] = live_rows(work)
    path.write_text(json.dumps(report, indent=2) + '\n')
    print(json.dumps(report, indent=2))
    print()
    if 'throughput' in report:
        t = report['throughput']
        for kind, runs, key in (('bare subscriber', t['bare_subscriber_runs'], 'taken'),
                                ('recorder', t['recorder_runs'], 'recorded')):
            for r in runs:
                own = r.get('recorder_cpu_us_per_msg', r.get('subscriber_cpu_us_per_msg'))
                print(f'{kind:15s} {r["rate_asked"]:6d} msg/s asked: '
                      f'{r["achieved_msgs_per_s"]:7.0f} sent/s, {r[key]}/{r["sent"]} '
                      f'({"lossless" if r["lossless"] else "LOSS"}), publish '
                      f'{r["publisher_cpu_us_per_msg"]:.1f} us, reader {own:.1f} us CPU/msg')
        print(f'bare mcap writer: {t["bare_mcap_writer"]["msgs_per_s"]:.0f} msg/s '
              f'({t["bare_mcap_writer"]["us_per_msg"]:.2f} us/msg); BagWriter alone: '
              f'{t["bag_writer_alone"]["msgs_per_s"]:.0f} msg/s '
              f'({t["bag_writer_alone"]["us_per_msg"]:.2f} us/msg); unmatched publish '
              f'{t["unmatched_publish_us_per_msg"]:.2f} us')
        ratio = t['ratio_recorder_to_bare_writer']
        sub_ratio = t['ratio_recorder_to_bare_subscriber']
        print(f'recorder best lossless {t["recorder_best_lossless_msgs_per_s"] or 0:.0f} msg/s: '
              f'{ratio or 0:.3f} of the bare writer (target 0.3), {sub_ratio or 0:.3f} of the '
              f'bare subscriber ({t["bare_subscriber_best_lossless_msgs_per_s"] or 0:.0f})')
    if 'live_view' in report:
        lv = report['live_view']
        for r in lv['runs']:
            print(f'realtime 1 kHz {"with" if r["live"] else "without"} ewb-live: late '
                  f'{r["late"]}/{r["steps"]} ({100 * (r["late_share"] or 0):.2f} %)'
                  + (f', {r["messages_to_the_client"]} messages to the client'
                     if r['live'] else ''))
        print(f'late share without {100 * (lv["late_share_without_live"] or 0):.2f} %, with '
              f'{100 * (lv["late_share_with_live"] or 0):.2f} %, noise between runs without '
              f'{100 * (lv["noise_between_runs_without_live"] or 0):.2f} % '
              f'({"within" if lv["within_noise"] else "OUTSIDE"} the noise)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
