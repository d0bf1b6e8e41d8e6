"""Benchmark (not a test): the ROS closed loop against a bare rclpy echo, same run, same machine.

* bare echo: two processes ping-pong a JointState (the encoder) and answer with a
  Vector3Stamped (the command), once through rclpy's default executor and once through the
  suite's take loop; round-trip p50/p99/max;
* realtime closed loop at 1 kHz (ewb-bringup): round trip encoder -> command measured by the
  plant, share of late periods;
* lockstep: simulated seconds per wall second.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

BIN = Path(sys.executable).parent

ECHO = textwrap.dedent('''
    import sys, time, json, rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ewb_msgs_py import interface as ifc
    from ewb_msgs_py.runtime import TakeLoop
    role, kind, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node('bench_echo_' + role)
    q = ifc.CONTROL_QOS
    if role == 'server':
        pub = node.create_publisher(ifc.Vector3Stamped, 'bench/pong', q)
        if kind == 'executor':
            node.create_subscription(ifc.JointState, 'bench/ping',
                                     lambda m: pub.publish(ifc.scalar_msg(0, m.position[0])), q)
            ex = SingleThreadedExecutor(); ex.add_node(node)
            end = time.monotonic() + seconds + 15
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
        else:
            sub = node.create_subscription(ifc.JointState, 'bench/ping', lambda m: None, q)
            loop = TakeLoop(node, [sub])
            end = time.monotonic() + seconds + 15
            while time.monotonic() < end:
                for _, m in loop.take(0.1):
                    pub.publish(ifc.scalar_msg(0, m.position[0]))
    else:
        import threading
        pub = node.create_publisher(ifc.JointState, 'bench/ping', q)
        got = threading.Event()
        if kind == 'executor':
            sub = node.create_subscription(ifc.Vector3Stamped, 'bench/pong',
                                           lambda m: got.set(), q)
            ex = SingleThreadedExecutor(); ex.add_node(node)
            threading.Thread(target=ex.spin, daemon=True).start()
            def wait():
                got.wait(1.0); got.clear()
        else:
            sub = node.create_subscription(ifc.Vector3Stamped, 'bench/pong', lambda m: None, q)
            loop = TakeLoop(node, [sub])
            def wait():
                while not loop.take(1.0):
                    pass
        while pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        rtt = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.monotonic()
            pub.publish(ifc.encoder_msg(0, 1.0, 2.0))
            wait()
            rtt.append(time.monotonic() - t0)
        rtt.sort()
        n = len(rtt)
        import os
        print(json.dumps({'round_trips': n, 'per_s': n / seconds,
                          'p50_us': 1e6 * rtt[n // 2], 'p99_us': 1e6 * rtt[int(0.99 * n)],
                          'max_us': 1e6 * rtt[-1]}), flush=True)
        os._exit(0)
''')


def echo(kind: str, seconds: float = 5.0) -> dict:
    with tempfile.NamedTemporaryFile('w', suffix='.py', delete=False) as fh:
        fh.write(ECHO)
    server = subprocess.Popen([sys.executable, fh.name, 'server', kind, str(seconds)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, fh.name, 'client', kind, str(seconds)],
                             capture_output=True, text=True, timeout=seconds + 60)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        server.kill()
        server.wait()
        os.unlink(fh.name)


def bringup(mode: str, duration: float) -> dict:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.monotonic()
        r = subprocess.run([str(BIN / 'ewb-bringup'), '--mode', mode, '--mu', '0.6',
                            '--duration', str(duration), '--out', out], capture_output=True,
                           text=True, timeout=600)
        wall = time.monotonic() - t0
        timing = json.loads((Path(out) / 'timing.json').read_text())
        metrics = json.loads((Path(out) / 'metrics.json').read_text())
    return {'exit_code': r.returncode, 'total_wall_s': wall, 'timing': timing,
            'settling_time_s': metrics['settling_time_s']}


def main() -> int:
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    report = {'echo_default_executor': echo('executor'), 'echo_take_loop': echo('take'),
              'realtime_1kHz': bringup('realtime', 5.0), 'lockstep': bringup('lockstep', 5.0)}
    lock = report['lockstep']['timing']
    report['lockstep']['real_time_factor'] = 5.0 / lock['run_wall_s']
    print(json.dumps(report, indent=2))
    rt = report['realtime_1kHz']['timing']
    print()
    for key in ('echo_default_executor', 'echo_take_loop'):
        e = report[key]
        print(f'{key:24s} p50 {e["p50_us"]:7.1f} us  p99 {e["p99_us"]:7.1f} us  '
              f'max {e["max_us"]:8.1f} us  ({e["per_s"]:.0f} round trips/s)')
    print(f'{"closed loop realtime":24s} p50 {rt["rtt_p50_us"]:7.1f} us  p99 '
          f'{rt["rtt_p99_us"]:7.1f} us  max {rt["rtt_max_us"]:8.1f} us  late periods '
          f'{rt["late"]}/{rt["steps"]} ({100 * rt["late_share"]:.1f} %)')
    print(f'{"lockstep":24s} {report["lockstep"]["real_time_factor"]:.2f}x real time')
    return 0


if __name__ == '__main__':
    sys.exit(main())
