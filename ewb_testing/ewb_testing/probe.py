"""A probe on any EWB topic, and one node as a process.

:class:`Probe` reads its topics on its own thread through the take loop the nodes use (an
executor would fall behind a 1 kHz loop), keeps the serialized samples with the time DDS
received them, decodes on demand, and publishes - serialized bytes it injects are remembered,
so the no-NaN checks skip exactly them. Readiness is the middleware's: :meth:`Probe.wait_matched`
returns once a writer has matched its readers (never a sleep that hopes discovery is done).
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
from typing import Any, Callable, Iterable

__all__ = ['Probe', 'NodeProcess', 'status_values', 'floats_of', 'all_finite',
           'processes_on_domain']

BIN = Path(sys.executable).parent


class NodeProcess:
    """A node in its own process (its own session); ``stop()`` sends SIGINT and returns the exit
    code. ``params`` become ``-p NAME:=VALUE``; ``env`` adds to the environment (a private
    ``ROS_DOMAIN_ID``); ``prefix`` runs before the node (``ip netns exec NS``)."""

    def __init__(self, name: str, executable: str, params: dict[str, Any], log_dir: Path,
                 extra_env: dict[str, str] | None = None, argv0: str | None = None,
                 ros_args: list[str] | None = None, prefix: list[str] | None = None) -> None:
        self.name = name
        args = [*(prefix or []), argv0 or str(BIN / executable), '--ros-args', '--log-level',
                'info', *(ros_args or [])]
        for key, value in params.items():
            if isinstance(value, bool):
                value = 'true' if value else 'false'
            elif isinstance(value, str):
                value = f'"{value}"' if not value or value[0].isdigit() else value
            args += ['-p', f'{key}:={value}']
        self.log_path = Path(log_dir) / f'{name}.log'
        env = dict(os.environ, **(extra_env or {}))
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL,
                                     stdout=open(self.log_path, 'w'), stderr=subprocess.STDOUT,
                                     env=env, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.proc.wait(5)
        return int(self.proc.returncode)

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')


def _probe_qos(ifc: Any, topic: str) -> Any:
    """How a probe reads ``topic``: as the nodes do, but the demand as deep as the control
    topics - a probe records everything, and a burst of demands ahead of /clock overflowed
    the nodes' 100-deep latched reader (141 samples wanted, fewer kept)."""
    if ifc.relative_topic(topic) == ifc.CLAMP_FORCE_DEMAND:
        return ifc.DEEP_DEMAND_QOS
    return ifc.qos_for(topic)


class Probe:
    """Reads ``topics`` (by name) and records (receive time, sample) in the background; can
    publish serialized samples too. Needs rclpy initialised (``context``: a context of its
    own, e.g. on a private domain)."""

    def __init__(self, topics: Iterable[str], context: Any = None) -> None:
        import rclpy
        from ewb_msgs_py import interface as ifc
        from ewb_runtime.take_loop import TakeLoop
        self.ifc = ifc
        self.node = rclpy.create_node(f'ewb_test_probe_{os.getpid()}_{id(self) % 10000}',
                                      context=context)
        self.topics = list(topics)
        self.types = {t: ifc.message_class(t) for t in self.topics}
        self.loop = TakeLoop(self.node)
        self.subs = {t: self.loop.subscribe(self.types[t], t, _probe_qos(ifc, t),
                                            lambda data, info, t=t: self._got(t, data, info))
                     for t in self.topics}
        self.raw: dict[str, list[tuple[float, bytes]]] = {t: [] for t in self.topics}
        self.infos: dict[str, list[dict[str, Any]]] = {t: [] for t in self.topics}
        self._decoded: dict[str, list[tuple[float, Any]]] = {t: [] for t in self.topics}
        self.injected: set[bytes] = set()
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _got(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        # When DDS received it (its reader's own stamp, system time), on the monotonic clock.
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

    def publisher(self, topic: str, qos: Any = None) -> Any:
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self._publishers[topic] = self.node.create_publisher(
                self.ifc.message_class(topic), topic, qos or self.ifc.qos_for_writer(topic))
        return pub

    def inject(self, topic: str, data: bytes) -> None:
        """Publish serialized ``data`` on ``topic``; the finite checks skip these bytes."""
        self.injected.add(bytes(data))
        self.publisher(topic).publish(bytes(data))

    def wait_matched(self, topic: str, readers: int = 1, timeout: float = 30.0) -> None:
        """Until this probe's writer on ``topic`` has matched ``readers`` readers."""
        pub = self.publisher(topic)
        self.wait_for(lambda: pub.get_subscription_count() >= readers, timeout,
                      f'{readers} reader(s) of {topic}')

    def wait_writers(self, topic: str, writers: int = 1, timeout: float = 30.0) -> None:
        """Until this probe's reader of ``topic`` has matched ``writers`` writers."""
        sub = self.subs[topic]
        self.wait_for(lambda: sub.get_publisher_count() >= writers, timeout,
                      f'{writers} writer(s) of {topic}')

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

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str) -> None:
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
        return float(self.ifc.stamp_to_s(msgs[-1][1].header.stamp)) if msgs else -1.0

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.node.destroy_node()


def status_values(st: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in st.values}


def floats_of(msg: Any) -> list[float]:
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
    """Whether every sample the suite published on ``topics`` is finite (injected skipped)."""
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


def processes_on_domain(domain: int | str) -> list[int]:
    """PIDs of live processes (not zombies) whose environment says ``ROS_DOMAIN_ID=domain``:
    what a test left running."""
    mine = f'ROS_DOMAIN_ID={domain}'.encode()
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            env = (entry / 'environ').read_bytes().split(b'\0')
            state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        if mine in env and state != 'Z':
            found.append(int(entry.name))
    return found
