"""Test support for the ROS tests: node processes, and a probe that sees every topic.

The probe collects serialized messages on its own thread through the same take loop the nodes
use (an executor would fall behind a 1 kHz loop), and decodes them on demand.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterable

BIN = Path(sys.executable).parent


def _processes():
    """(pid, /proc/<pid> entry) of every process but this one."""
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            yield int(entry.name), entry


def stat_fields(pid: int) -> list[str]:
    """``/proc/PID/stat`` after the command name: state first, then ppid, pgrp, ... (OSError
    if the process is gone)."""
    return open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()


def processes_in_groups(groups: set[int]) -> list[int]:
    """Live processes whose process group is one of ``groups``."""
    found = []
    for pid, _ in _processes():
        try:
            if os.getpgid(pid) in groups:
                found.append(pid)
        except ProcessLookupError:
            continue
    return found


def ros_processes_of_this_session() -> list[int]:
    """PIDs of live processes carrying this test session's ROS_DOMAIN_ID (orphan check)."""
    mine = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'.encode()
    found = []
    for pid, entry in _processes():
        try:
            env = (entry / 'environ').read_bytes().split(b'\0')
            state = stat_fields(pid)[0]
        except OSError:
            continue
        if mine in env and state != 'Z':
            found.append(pid)
    return found


def holds_cpu_latency_request(pid: int) -> bool:
    """Whether process ``pid`` has the PM QoS device open (its CPU latency request): by the
    process, not by the kernel's aggregate, which any other holder would set."""
    try:
        fds = list(Path(f'/proc/{pid}/fd').iterdir())
    except OSError:
        return False
    for fd in fds:
        try:
            if os.readlink(fd) == '/dev/cpu_dma_latency':
                return True
        except OSError:
            continue
    return False


# The node processes an ewb-bringup started, by node name (shared with the long-run bench).
from ewb_bringup.processes import node_children  # noqa: E402,F401


def pause_node_during_run(proc: subprocess.Popen, node: str, at_sim_s: float,
                          pause_s: float = 0.3,
                          timeout: float = 300.0) -> tuple[str, str, float]:
    """SIGSTOP the node process ``node`` of an ``ewb-bringup`` run (``proc``) for ``pause_s``
    - as this VM stops processes by itself - once /clock has passed ``at_sim_s`` (simulated),
    and wait for the run to end. Returns its stdout, stderr, and when the stop began (s after
    this call). Needs rclpy initialised (the ``ros`` fixture). Timed by the run's own clock,
    not from the launch: connecting 14 processes took 1-4 s here, and a stop timed from the
    launch once fell before the run began."""
    from ewb_msgs_py import interface as ifc
    clock = Probe([ifc.CLOCK])
    try:
        t0 = time.monotonic()
        deadline = t0 + 120.0
        while node not in node_children(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        pid = node_children(proc.pid)[node]

        def sim_s() -> float:
            msgs = clock.messages(ifc.CLOCK)
            return msgs[-1][1].clock.sec + 1e-9 * msgs[-1][1].clock.nanosec if msgs else -1.0
        while sim_s() < at_sim_s and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert proc.poll() is None, 'the run ended before the stop'
        stopped = time.monotonic() - t0
        os.kill(pid, signal.SIGSTOP)
        time.sleep(pause_s)
        os.kill(pid, signal.SIGCONT)
        out, err = proc.communicate(timeout=timeout)
    finally:
        clock.close()
        if proc.poll() is None:
            proc.kill()
    return out, err, stopped


class NodeProcess:
    """A node in its own process; ``stop()`` sends SIGINT and returns the exit code."""

    def __init__(self, name: str, executable: str, params: dict[str, Any],
                 log_dir: Path, extra_env: dict[str, str] | None = None,
                 argv0: str | None = None, ros_args: list[str] | None = None,
                 prefix: list[str] | None = None) -> None:
        self.name = name
        args = [*(prefix or []), argv0 or str(BIN / executable), '--ros-args', '--log-level',
                'info', *(ros_args or [])]
        for key, value in params.items():
            if isinstance(value, bool):
                value = 'true' if value else 'false'
            elif isinstance(value, str):
                value = f'"{value}"' if not value or value[0].isdigit() else value
            args += ['-p', f'{key}:={value}']
        self.log_path = log_dir / f'{name}.log'
        env = dict(os.environ, **(extra_env or {}))
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL,
                                     stdout=open(self.log_path, 'w'), stderr=subprocess.STDOUT,
                                     env=env, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        return self.proc.returncode

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')


class Probe:
    """Subscribes to topics (by name) and records (receive time, message) in the background.

    It can also inject serialized messages (:meth:`publisher`, :meth:`inject`); the no-NaN
    checks skip exactly the bytes it injected.
    """

    def __init__(self, topics: Iterable[str]) -> None:
        import rclpy
        from ewb_msgs_py import interface as ifc
        from ewb_runtime.take_loop import TakeLoop
        self.ifc = ifc
        self.node = rclpy.create_node(f'ewb_test_probe_{os.getpid()}')
        self.topics = list(topics)
        self.types = {t: ifc.message_class(t) for t in self.topics}
        self.loop = TakeLoop(self.node)
        for t in self.topics:
            self.loop.subscribe(self.types[t], t, ifc.qos_for(t),
                                lambda data, info, t=t: self._got(t, data, info))
        self.raw: dict[str, list[tuple[float, bytes]]] = {t: [] for t in self.topics}
        self.infos: dict[str, list[dict]] = {t: [] for t in self.topics}
        self._decoded: dict[str, list] = {t: [] for t in self.topics}
        self.injected: set[bytes] = set()
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _got(self, topic: str, data: bytes, info: dict) -> None:
        # When DDS received it (its reader's own stamp, system time), on the monotonic clock:
        # this thread can be tens of ms behind on a loaded machine, and a fault's report time
        # is the middleware's, not this Python thread's.
        now = time.monotonic()
        got_ns = info.get('received_timestamp') or 0
        t = min(now, got_ns * 1e-9 + now - time.time()) if got_ns > 0 else now
        with self._lock:
            self.raw[topic].append((t, data))
            self.infos[topic].append(info)

    def _run(self) -> None:
        while not self._stop:
            try:
                self.loop.spin_once(0.02)
            except Exception:  # noqa: BLE001 - context shut down
                return

    def publisher(self, topic: str, qos=None):
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self._publishers[topic] = self.node.create_publisher(
                self.ifc.message_class(topic), topic, qos or self.ifc.qos_for_writer(topic))
        return pub

    def inject(self, topic: str, data: bytes) -> None:
        """Publish serialized ``data`` on ``topic``; the finite checks skip these bytes."""
        self.injected.add(bytes(data))
        self.publisher(topic).publish(bytes(data))

    def messages(self, topic: str) -> list[tuple[float, Any]]:
        from rclpy.serialization import deserialize_message
        with self._lock:
            raw = list(self.raw[topic])
        done = self._decoded[topic]
        done.extend((t, deserialize_message(b, self.types[topic])) for t, b in raw[len(done):])
        return list(done)

    def count(self, topic: str) -> int:
        with self._lock:
            return len(self.raw[topic])

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.01)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def statuses(self, name: str) -> list[tuple[float, Any]]:
        """Statuses of the node with fully qualified name ``name`` (``/ewb_plant``...)."""
        out = []
        for t, arr in self.messages(self.ifc.DIAGNOSTICS):
            for st in arr.status:
                if st.name == name:
                    out.append((t, st))
        return out

    def last_stamp_s(self, topic: str) -> float:
        msgs = self.messages(topic)
        return self.ifc.stamp_to_s(msgs[-1][1].header.stamp) if msgs else -1.0

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.node.destroy_node()


def status_values(st) -> dict[str, str]:
    return {kv.key: kv.value for kv in st.values}


def floats_of(msg) -> list[float]:
    """Every float carried by one of the suite's messages (for the no-NaN checks)."""
    name = type(msg).__name__
    if name == 'JointState':
        return [*msg.position, *msg.velocity, *msg.effort]
    if name == 'WrenchStamped':
        f, t = msg.wrench.force, msg.wrench.torque
        return [f.x, f.y, f.z, t.x, t.y, t.z]
    if name == 'Vector3Stamped':
        return [msg.vector.x, msg.vector.y, msg.vector.z]
    return []


def all_finite(probe: Probe, topics: Iterable[str]) -> tuple[bool, str]:
    """Whether every message the suite published on ``topics`` is finite (injected ones
    skipped)."""
    from rclpy.serialization import deserialize_message
    for topic in topics:
        with probe._lock:
            raw = [b for _, b in probe.raw[topic]]
        for data in raw:
            if data in probe.injected:
                continue
            msg = deserialize_message(data, probe.types[topic])
            if not all(math.isfinite(v) for v in floats_of(msg)):
                return False, f'{topic}: {msg}'
    return True, ''


def set_parameters(node_name: str, values: dict[str, Any], timeout: float = 10.0):
    """Set parameters on another node through its service; returns the SetParametersResult list."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    node = rclpy.create_node(f'ewb_test_params_{os.getpid()}_{int(time.monotonic() * 1e6)}')
    try:
        client = node.create_client(SetParameters, f'/{node_name.strip("/")}/set_parameters')
        assert client.wait_for_service(timeout_sec=timeout), f'{node_name} has no parameters'
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        future = client.call_async(req)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        assert future.done(), 'set_parameters did not answer'
        return future.result().results
    finally:
        node.destroy_node()


def get_parameters(node_name: str, names: list[str], timeout: float = 10.0) -> dict[str, Any]:
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    node = rclpy.create_node(f'ewb_test_getp_{os.getpid()}_{int(time.monotonic() * 1e6)}')
    try:
        client = node.create_client(GetParameters, f'/{node_name.strip("/")}/get_parameters')
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(GetParameters.Request(names=names))
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}
    finally:
        node.destroy_node()
