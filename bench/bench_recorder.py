"""Benchmark (not a test): recorder throughput without loss against a bare mcap writer.

One run, one machine: the recorder node in its own process takes encoder messages published
from this process at increasing rates (2 s each); a rate counts when every message reached the
bag. Beside it, mcap's Writer alone writes the same serialized messages (zstd chunks, as the
recorder) as fast as it can.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
RATES = (2000, 5000, 10000, 20000, 40000)
SECONDS = 2.0


def bag_count(bag: Path) -> tuple[int, int]:
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    size = sum(f.stat().st_size for f in bag.iterdir())
    return meta['message_count'], size


def record_at(rate: int, work: Path) -> dict:
    import rclpy
    from rclpy.serialization import serialize_message
    from ewb_msgs_py import interface as ifc
    bag = work / f'bag_{rate}'
    rec = subprocess.Popen([str(BIN / 'ewb-recorder'), '--ros-args', '--log-level', 'warn',
                            '-p', f'output:={bag}', '-p', f'topics:={ifc.ENCODER}'],
                           stdin=subprocess.DEVNULL, start_new_session=True)
    node = rclpy.create_node(f'bench_pub_{rate}')
    pub = node.create_publisher(ifc.JointState, ifc.ENCODER, ifc.CONTROL_QOS)
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    n = int(rate * SECONDS)
    payload = 0
    t0 = time.monotonic()
    for k in range(n):
        msg = ifc.encoder_msg(k * 1000, float(k), 1.0)
        pub.publish(msg)
        if k == 0:
            payload = len(serialize_message(msg))
        wait = t0 + (k + 1) / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    elapsed = time.monotonic() - t0
    time.sleep(1.0)
    os.killpg(rec.pid, signal.SIGINT)
    rec.wait(30)
    node.destroy_node()
    recorded, size = bag_count(bag)
    return {'rate_asked': rate, 'sent': n, 'recorded': recorded, 'lossless': recorded == n,
            'achieved_msgs_per_s': n / elapsed, 'payload_MB_per_s': n * payload / elapsed / 1e6,
            'bag_bytes': size}


def bare_mcap(n: int = 200_000) -> dict:
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from ewb_msgs_py import interface as ifc
    from ewb_recorder.bag import message_definition
    data = [serialize_message(ifc.encoder_msg(k * 1000, float(k), 1.0)) for k in range(n)]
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
    return {'messages': n, 'msgs_per_s': n / dt,
            'payload_MB_per_s': sum(map(len, data)) / dt / 1e6}


def main() -> int:
    import rclpy
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    rclpy.init()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [record_at(rate, Path(tmp)) for rate in RATES]
    rclpy.shutdown()
    base = bare_mcap()
    best = max((r for r in runs if r['lossless']), key=lambda r: r['achieved_msgs_per_s'],
               default=None)
    report = {'recorder_runs': runs, 'bare_mcap_writer': base,
              'recorder_best_lossless_msgs_per_s': best and best['achieved_msgs_per_s'],
              'ratio_recorder_to_bare': best and best['achieved_msgs_per_s'] / base['msgs_per_s']}
    print(json.dumps(report, indent=2))
    print()
    for r in runs:
        print(f"recorder at {r['rate_asked']:6d} msg/s asked: {r['achieved_msgs_per_s']:8.0f} "
              f"sent/s, recorded {r['recorded']}/{r['sent']} "
              f"({'lossless' if r['lossless'] else 'LOSS'}), {r['payload_MB_per_s']:.2f} MB/s")
    print(f"bare mcap writer: {base['msgs_per_s']:.0f} msg/s, {base['payload_MB_per_s']:.1f} MB/s")
    if best:
        print(f"recorder best lossless / bare writer: {report['ratio_recorder_to_bare']:.3f}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
