"""Live view in Foxglove: ewb-live over a real WebSocket, and the
progress line of ewb-bringup.

The client here is the ``websockets`` package speaking the foxglove-sdk protocol
(``foxglove.sdk.v1``: JSON serverInfo/advertise/subscribe, binary message data and time), and
it decodes the CDR with the schema each channel advertises (mcap-ros2-support's decoder).
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import socket
import struct
import subprocess
import threading
import time
from typing import Any

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ewb_recorder.bag import read_raw, stamp_of_cdr
from ros_support import (BIN, NodeProcess, Probe, ros_processes_of_this_session,
                         status_values)

pytestmark = pytest.mark.timeout(300)

ENCODER = ifc.topic_in('', ifc.ENCODER)
VOLTAGE = ifc.topic_in('', ifc.MOTOR_VOLTAGE)
SUBPROTOCOL = 'foxglove.sdk.v1'


class FoxgloveClient:
    """A Foxglove WebSocket client on its own thread: connects (retrying until ``timeout``),
    subscribes to ``topics`` once they are advertised, and collects every message (log time,
    payload) and every time message."""

    def __init__(self, port: int, topics: list[str], timeout: float = 30.0) -> None:
        self.port, self.topics, self.timeout = port, topics, timeout
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        self.times: list[int] = []
        self.server_info: dict[str, Any] = {}
        self.subscribed = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _connect(self) -> Any:
        from websockets.sync.client import connect
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                return connect(f'ws://127.0.0.1:{self.port}', subprotocols=[SUBPROTOCOL],
                               open_timeout=2, max_size=None)
            except OSError:
                if time.monotonic() > deadline or self._stop.is_set():
                    raise
                time.sleep(0.05)

    def _run(self) -> None:
        try:
            ws = self._connect()
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
            return
        by_sub: dict[int, str] = {}
        with ws:
            assert ws.subprotocol == SUBPROTOCOL
            while not self._stop.is_set():
                try:
                    frame = ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                except Exception:  # noqa: BLE001 - the server went away
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg['op'] == 'serverInfo':
                        self.server_info = msg
                    elif msg['op'] == 'advertise':
                        for ch in msg['channels']:
                            self.channels[ch['topic']] = ch
                        wanted = [t for t in self.topics if t in self.channels
                                  and t not in by_sub.values()]
                        subs = []
                        for t in wanted:
                            sid = len(by_sub) + 1
                            by_sub[sid] = t
                            subs.append({'id': sid, 'channelId': self.channels[t]['id']})
                        if subs:
                            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                        if set(by_sub.values()) == set(self.topics):
                            self.subscribed.set()
                elif frame[0] == 0x01:                         # message data
                    sid, log_ns = struct.unpack_from('<IQ', frame, 1)
                    self.messages[by_sub[sid]].append((log_ns, bytes(frame[13:])))
                elif frame[0] == 0x02:                         # time
                    self.times.append(struct.unpack_from('<Q', frame, 1)[0])

    def count(self, topic: str) -> int:
        return len(self.messages[topic])

    def decoder(self, topic: str) -> Any:
        """Decode this topic's CDR with the schema its channel advertised."""
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory
        ch = self.channels[topic]
        assert ch['encoding'] == 'cdr' and ch['schemaEncoding'] == 'ros2msg'
        schema = Schema(id=1, name=ch['schemaName'], encoding='ros2msg',
                        data=ch['schema'].encode())
        return DecoderFactory().decoder_for('cdr', schema)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)


def _port_of(node: NodeProcess, timeout: float = 30.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(r'ws://127\.0\.0\.1:(\d+)', node.log())
        if m:
            return int(m.group(1))
        assert node.alive(), node.log()[-2000:]
        time.sleep(0.05)
    raise AssertionError(f'ewb-live did not say its port: {node.log()[-2000:]}')


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _start_plant(node: Any, timeout: float = 20.0) -> None:
    import rclpy
    from std_srvs.srv import Trigger
    client = node.create_client(Trigger, '/ewb_plant/start')
    assert client.wait_for_service(timeout_sec=timeout)
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    assert future.done() and future.result().success


def test_a_lockstep_run_reaches_a_websocket_client_complete_and_as_recorded(ros, tmp_path,
                                                                            report):
    """Acceptance: encoder and voltage counts equal the plant's and the controller's own
    counters, values equal the bag's, the server's time follows /clock."""
    import rclpy
    bag = tmp_path / 'bag'
    probe = Probe((ifc.DIAGNOSTICS,))
    live = NodeProcess('live', 'ewb-live', {'port': 0, 'mode': 'lockstep'}, tmp_path)
    rec = NodeProcess('recorder', 'ewb-recorder', {'output': str(bag)}, tmp_path)
    nodes = [NodeProcess('plant', 'ewb-plant', {'mode': 'lockstep', 'autostart': False,
                                                'duration_s': 1.0, 'pad_mu': '0.6'}, tmp_path),
             NodeProcess('controller', 'ewb-controller', {'mode': 'lockstep'}, tmp_path),
             NodeProcess('demand', 'ewb-demand', {'profile': 'step:30000', 'mode': 'lockstep'},
                         tmp_path)]
    node = rclpy.create_node('ewb_test_live_starter')
    client = FoxgloveClient(_port_of(live), [ENCODER, VOLTAGE, ifc.CLOCK])
    try:
        assert client.subscribed.wait(30), (client.error, list(client.channels))
        # Every reader matched (controller, recorder, live view on the plant's side...).
        probe.wait_for(lambda: node.count_subscribers(ENCODER) >= 3
                       and node.count_subscribers(VOLTAGE) >= 3
                       and node.count_publishers(VOLTAGE) >= 1
                       and node.count_subscribers(ifc.topic_in('', ifc.CLAMP_FORCE_DEMAND)) >= 3,
                       30, 'the graph')
        time.sleep(0.5)
        _start_plant(node)
        probe.wait_for(lambda: any(st.message == 'finished'
                                   for _, st in probe.statuses('/ewb_plant')), 120, 'the run')
        n = -1
        while n != client.count(ENCODER):             # until nothing more arrives
            n = client.count(ENCODER)
            time.sleep(0.5)
    finally:
        codes = {x.name: x.stop() for x in nodes}
        codes.update(live=live.stop(), recorder=rec.stop())
        client.close()
        node.destroy_node()
        probe.close()
    assert set(codes.values()) == {0}, (codes, live.log()[-2000:])
    assert client.server_info['capabilities'] == ['time']
    # The nodes' own final counters, as the bag holds them.
    from ewb_recorder.bag import read_messages
    finals = {st.name: status_values(st) for topic, _, _, arr in read_messages(bag)
              if topic == ifc.DIAGNOSTICS for st in arr.status
              if st.message in ('finished', 'stopped')}
    published = int(finals['/ewb_plant']['published'])
    voltages = int(finals['/ewb_controller']['published_voltage'])
    assert published == 1001                      # 1 s at 1 kHz and the initial sample
    wire = {t: [d for topic, _, d in read_raw(bag) if topic == t]
            for t in (ENCODER, VOLTAGE, ifc.CLOCK)}
    got = client.messages
    # Complete: the plant's samples and its end-of-run marker; every command.
    assert client.count(ENCODER) == published + 1 == len(wire[ENCODER])
    assert client.count(VOLTAGE) == voltages == len(wire[VOLTAGE])
    # As the wire carried them: byte-identical to the bag, in order.
    assert [d for _, d in got[ENCODER]] == wire[ENCODER]
    assert [d for _, d in got[VOLTAGE]] == wire[VOLTAGE]
    # Decoded with the advertised schema: the values the bag holds.
    enc = client.decoder(ENCODER)
    bag_enc = [m for topic, _, _, m in read_messages(bag) if topic == ENCODER]
    assert [list(enc(d).position) for _, d in got[ENCODER]] == [list(m.position)
                                                                 for m in bag_enc]
    volt = client.decoder(VOLTAGE)
    assert [volt(d).vector.x for _, d in got[VOLTAGE]] == [
        m.vector.x for topic, _, _, m in read_messages(bag) if topic == VOLTAGE]
    # Simulated time: message log times are the header stamps; the server's time is /clock.
    assert all(log == stamp_of_cdr(d) for log, d in got[ENCODER] + got[VOLTAGE])
    # Time follows /clock: every clock sample the server took is broadcast, in order (both
    # readers of /clock are best effort, as every clock reader: the bag and the server may
    # each miss a different sample, so the comparison is with what the plant publishes).
    clock = [stamp_of_cdr(d) for d in wire[ifc.CLOCK]]
    served = [stamp_of_cdr(d) for _, d in got[ifc.CLOCK]]
    assert client.times and client.times == sorted(client.times) == served
    assert [log for log, _ in got[ifc.CLOCK]] == served
    period_ns = 5_000_000                          # the plant's clock_period_s
    last_ns = max(stamp_of_cdr(d) for d in wire[ENCODER])
    assert all(t % period_ns == 0 and 0 <= t <= last_ns for t in client.times)
    assert client.times[-1] >= last_ns - period_ns
    assert len(set(client.times) & set(clock)) >= 0.9 * len(set(clock))
    report(f'ewb-live, lockstep 1 s: {client.count(ENCODER)} encoder and '
           f'{client.count(VOLTAGE)} voltage messages to a WebSocket client (plant published '
           f'{published}, controller {voltages}), {len(client.times)} time messages '
           f'(/clock: {len(clock)})')
    assert ros_processes_of_this_session() == []


def _run_on_a_terminal(argv: list[str], timeout: float) -> tuple[int, str]:
    """Run ``argv`` with stdout on a pseudo-terminal; (exit code, what it drew)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave)
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:                       # the child closed the terminal
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    proc.wait(30)
    os.close(master)
    return proc.returncode, out.decode(errors='replace')


def test_bringup_live_keeps_lockstep_equal_to_the_offline_run_and_shows_progress(ros,
                                                                                 tmp_path):
    """ewb-bringup --live PORT: the live view is served while the run stays equal to ewb-sim
    run at every step; on a terminal the run shows its progress, off one it does not."""
    from ewb_sim.io import read_trace_csv
    from ewb_sim.metrics import TRACE_COLUMNS
    port = _free_port()
    client = FoxgloveClient(port, [ENCODER], timeout=60)
    try:
        code, screen = _run_on_a_terminal(
            [str(BIN / 'ewb-bringup'), '--mode', 'lockstep', '--mu', '0.6', '--force', '30000',
             '--duration', '2', '--live', str(port), '--out', str(tmp_path / 'ros')], 240)
    finally:
        client.close()
    assert code == 0, screen
    assert client.error is None and client.count(ENCODER) > 100, client.error
    # Progress: simulated time, real-time factor and late periods, redrawn on one line.
    lines = re.findall(r'sim +([0-9.]+) s / 2 s +([0-9.]+)x real time +late periods (\d+)/(\d+)',
                       screen)
    assert lines and '\r' in screen, screen[:2000]
    assert [float(s) for s, *_ in lines] == sorted(float(s) for s, *_ in lines)
    sim = subprocess.run([str(BIN / 'ewb-sim'), 'run', '--mu', '0.6', '--force', '30000',
                          '--duration', '2', '--out', str(tmp_path / 'sim'), '--no-plot'],
                         capture_output=True, timeout=120)
    assert sim.returncode == 0
    ros = read_trace_csv(tmp_path / 'ros' / 'trace.csv')
    off = read_trace_csv(tmp_path / 'sim' / 'trace.csv')
    assert ros.shape == off.shape == (2000, len(TRACE_COLUMNS))
    for name in ('clamp_force_N', 'voltage_V', 'mu_hat', 'motor_angle_rad'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(off[:, i]), 1e-6 * np.max(np.abs(off[:, i])))
        assert np.max(np.abs(ros[:, i] - off[:, i]) / scale) <= 1e-9, name
    # What the viewer saw is what was simulated (the samples it got, by stamp).
    decode = client.decoder(ENCODER)
    t = off[:, TRACE_COLUMNS.index('t')]
    theta = off[:, TRACE_COLUMNS.index('motor_angle_rad')]
    seen = {round(log * 1e-9, 9): decode(d).position[0] for log, d in client.messages[ENCODER]
            if decode(d).position}
    common = [k for k, tk in enumerate(np.round(t, 9)) if tk in seen]
    assert len(common) > 100
    assert all(seen[round(t[k], 9)] == pytest.approx(theta[k], rel=1e-9, abs=1e-12)
               for k in common)
    # Off a terminal: not a byte of progress.
    r = subprocess.run([str(BIN / 'ewb-bringup'), '--mode', 'lockstep', '--duration', '0.2',
                        '--out', str(tmp_path / 'quiet')], capture_output=True, text=True,
                       timeout=240, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert 'real time' not in r.stdout + r.stderr and '\r' not in r.stdout
    assert ros_processes_of_this_session() == []


def test_the_progress_line_is_drawn_on_a_terminal_only():
    from ewb_bringup.progress import Progress, progress_line
    plants = {'/ewb_plant': {'sim_time_s': '1.5', 'run_wall_s': '1.2', 'late': '3',
                             'steps': '1500'}}
    assert progress_line(plants, 2.0) == ('sim    1.500 s / 2 s   1.25x real time  late '
                                          'periods 3/1500 (0.2 %)')
    # Several corners: the slowest one's time and rate, late periods summed.
    four = {f'/{c}/ewb_plant': {'sim_time_s': str(1.0 + 0.1 * i), 'run_wall_s': '2.0',
                                'late': str(i), 'steps': '1000'} for i, c in
            enumerate(('fl', 'fr', 'rl', 'rr'))}
    assert progress_line(four).startswith('sim    1.000 s   0.50x real time  late periods '
                                          '6/4000')
    master, slave = pty.openpty()
    read_fd, write_fd = os.pipe()
    with open(slave, 'w') as tty, open(write_fd, 'w') as pipe:
        on_tty, on_pipe = Progress(tty, 2.0, 0.0), Progress(pipe, 2.0, 0.0)
        for p in (on_tty, on_pipe):
            p({'wall_s': 1.0, 'plants': plants})
            p({'done': True})
    # A pty hands its bytes over in pieces: read until the line's end (or 5 s).
    drawn, deadline = '', time.monotonic() + 5
    while not drawn.endswith('\n') and time.monotonic() < deadline:
        if select.select([master], [], [], 0.1)[0]:
            drawn += os.read(master, 4096).decode()
    os.close(master)
    assert drawn.startswith('\rsim    1.500 s') and drawn.endswith('\n')
    assert os.read(read_fd, 4096) == b''
    os.close(read_fd)


@pytest.mark.parametrize('params, needle', [
    ({'port': 70000}, 'port'), ({'topics': 'ewb/banana'}, 'ewb/banana'),
    ({'mode': 'sometimes'}, 'mode')])
def test_bad_live_parameters_are_refused_with_one_line(tmp_path, params, needle):
    args = [str(BIN / 'ewb-live'), '--ros-args', '--log-level', 'warn']
    for k, v in params.items():
        args += ['-p', f'{k}:={v}']
    r = subprocess.run(args, capture_output=True, text=True, timeout=60,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in r.stderr, r.stderr


def test_a_port_in_use_is_refused_naming_it(tmp_path):
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([str(BIN / 'ewb-live'), '--ros-args', '--log-level', 'warn',
                            '-p', f'port:={port}'], capture_output=True, text=True, timeout=60,
                           stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f'port={port}' in lines[0], r.stderr
