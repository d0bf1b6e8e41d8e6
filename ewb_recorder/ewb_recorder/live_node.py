"""Live view node (``ewb-live``; ``ros2 run ewb_recorder live``): a Foxglove WebSocket server.

Serves every EWB topic of every corner in ``corners`` (or the ``topics`` list) to Foxglove, on
the ``foxglove-sdk`` package's WebSocket server at ``host:port``: one channel per topic with
the type's ``ros2msg`` schema (every dependency appended, as in the bags) and message encoding
``cdr``; each message is the CDR bytes as the wire carried them, never decoded. Clients speak
the SDK's ``foxglove.sdk.v1`` subprotocol (Foxglove's "Foxglove WebSocket" connection).

Time (the server has the ``time`` capability):

lockstep
    the server's time follows ``/clock`` (every clock sample is broadcast as it arrives), and a
    message's log time is its header stamp - simulated time, so a plot's time axis is the
    simulation's; messages without a stamp (/diagnostics) get the latest ``/clock`` time.
realtime
    wall time is broadcast every ``time_period_s`` and a message's log time is when DDS
    received it.

It reads the topics as the recorder does: the suite's QoS (reliable and transient-local on the
control topics, so a viewer that matches late still gets the first samples (in realtime the
last 0.2 s of them); /diagnostics and the clocks 1000 deep), the take loop (every ready sample
of every topic taken in one pass, no executor callback per message). It never slows the control
loop: the loop nodes run above it (SCHED_FIFO in realtime; give this node a
``realtime_priority`` below theirs, as ``ewb-bringup --live`` does, so that ordinary processes
cannot starve it - a reliable reader that stops taking makes the writers' publishes slower),
and a client that cannot keep up loses the oldest messages in the SDK's per-client backlog
(``message_backlog``), never the node's readers. ``bench/bench_recorder.py`` measures the
realtime loop's late periods with and without it. Its FIFO load counts towards the kernel's RT
throttling, which stalls the loops too (README, real-time limits).
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from typing import Any, Callable

import foxglove
from foxglove.websocket import Capability, ServerListener

from ewb_msgs_py import cdr, interface as ifc
from ewb_recorder.bag import message_definition, stamp_of_cdr
from ewb_recorder.recorder_node import reader_qos, recorded_topics
from rclpy.node import Node

from ewb_runtime.config import CommonConfig, param
from ewb_runtime.node import enter_loop, node_parts
from ewb_runtime.parameters import ParamSpec, config_from_values, specs_of
from ewb_runtime.process import StartupRefused, running
from ewb_runtime.take_loop import TakeLoop

__all__ = ['LiveConfig', 'LiveNode', 'SUBPROTOCOL', 'main', 'live_specs']

#: The WebSocket subprotocol of the foxglove-sdk server.
SUBPROTOCOL = 'foxglove.sdk.v1'
_DEFAULT_TOPICS = ','.join([*ifc.CORNER_TOPICS, ifc.DIAGNOSTICS, ifc.CLOCK])


@dataclasses.dataclass(frozen=True)
class LiveConfig:
    port: int = dataclasses.field(default=8765, metadata=param(
        'TCP port of the Foxglove WebSocket server (0: any free port, logged).',
        range=(0, 65535)))
    host: str = dataclasses.field(default='127.0.0.1', metadata=param(
        'Address to listen on (0.0.0.0: every interface).'))
    corners: str = dataclasses.field(default='', metadata=param(
        'Comma-separated corner namespaces (fl,fr,rl,rr); empty: the topics without a '
        'namespace.'))
    topics: str = dataclasses.field(default=_DEFAULT_TOPICS, metadata=param(
        'Comma-separated EWB topics to serve (relative names are served in every corner).'))
    mode: str = dataclasses.field(default='lockstep', metadata=param(
        'lockstep: time from /clock, log times from the header stamps; realtime: wall time.',
        choices=ifc.MODES))
    time_period_s: float = dataclasses.field(default=0.05, metadata=param(
        'Realtime: wall time is broadcast this often, s.', range=(0.001, 10.0)))
    message_backlog: int = dataclasses.field(default=8192, metadata=param(
        'Messages buffered per client; a slower client loses the oldest.',
        range=(16, 10_000_000)))


class _Listener(ServerListener):
    """The server's subscribe/unsubscribe callbacks (SDK threads): who watches what."""

    def __init__(self, node: 'LiveNode') -> None:
        self._node = node

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._node.lock:
            self._node.client_subscriptions += 1
        self._node.get_logger().info(f'client {client.id} subscribed to {channel.topic}')

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._node.lock:
            self._node.client_subscriptions -= 1


def live_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(LiveConfig)]


def _check(v: dict[str, Any]) -> None:
    config_from_values(LiveConfig, v)
    for topic in (t.strip() for t in v['topics'].split(',') if t.strip()):
        try:
            ifc.relative_topic(topic)
        except KeyError:
            raise ValueError(f'topics: {topic!r} is not an EWB topic') from None


class LiveNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_live')
        self.params, self.status, self.common = node_parts(
            self, live_specs(), self._ok_message, self._values, _check)
        self.cfg: LiveConfig = self.params.config(LiveConfig)
        self.loop = TakeLoop(self)
        self.lockstep = self.cfg.mode == 'lockstep'
        self.lock = threading.Lock()
        self.client_subscriptions = 0
        self.forwarded: dict[str, int] = {}
        self.clock_ns = 0
        self.fox = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name='ewb-live', host=self.cfg.host, port=self.cfg.port,
                capabilities=[Capability.Time], server_listener=_Listener(self),
                context=self.fox, message_backlog_size=self.cfg.message_backlog)
        except Exception as exc:  # noqa: BLE001 - the SDK raises RuntimeError/OSError kinds
            raise StartupRefused(f'port={self.cfg.port}: cannot listen on '
                                 f'{self.cfg.host}:{self.cfg.port}: {exc}') from None
        self.port = self.server.port
        self.channels: dict[str, Any] = {}
        schemas: dict[str, Any] = {}
        for topic in recorded_topics(self.cfg.corners, self.cfg.topics):
            rel = ifc.relative_topic(topic)
            type_name = ('rosgraph_msgs/msg/Clock' if rel == ifc.CORNER_CLOCK
                         else ifc.EWB_TOPICS[rel])
            if type_name not in schemas:
                text, _ = message_definition(type_name)
                schemas[type_name] = foxglove.Schema(name=type_name, encoding='ros2msg',
                                                     data=text.encode())
            self.channels[topic] = foxglove.Channel(
                topic, schema=schemas[type_name], message_encoding='cdr', context=self.fox)
            self.forwarded[topic] = 0
            msg_type = ifc.message_class(topic)
            if rel in (ifc.CLOCK, ifc.CORNER_CLOCK):
                handler = self._clock_handler(topic, rel == ifc.CLOCK)
            else:
                stamped = rel != ifc.DIAGNOSTICS
                handler = self._handler(topic, stamped)
            self.loop.subscribe(msg_type, topic, reader_qos(topic), handler)
        # The port is the one fact a user needs: say it whatever the log level.
        print(f'ewb-live: Foxglove WebSocket server on ws://{self.cfg.host}:{self.port} '
              f'({SUBPROTOCOL}), {len(self.channels)} topics, {self.cfg.mode} time',
              file=sys.stderr, flush=True)

    # -- the hot path ---------------------------------------------------------------------------
    def _handler(self, topic: str, stamped: bool) -> Callable[[bytes, dict[str, Any]], None]:
        log = self.channels[topic].log
        forwarded = self.forwarded
        if self.lockstep:
            def on_message(data: bytes, info: dict[str, Any]) -> None:
                log(data, log_time=stamp_of_cdr(data) if stamped else self.clock_ns)
                forwarded[topic] += 1
        else:
            def on_message(data: bytes, info: dict[str, Any]) -> None:
                log(data, log_time=info.get('received_timestamp') or time.time_ns())
                forwarded[topic] += 1
        return on_message

    def _clock_handler(self, topic: str, server_time: bool
                       ) -> Callable[[bytes, dict[str, Any]], None]:
        log = self.channels[topic].log
        forwarded = self.forwarded
        broadcast = self.server.broadcast_time

        def on_clock(data: bytes, info: dict[str, Any]) -> None:
            try:
                t_ns = cdr.decode_clock(data)
            except ValueError:
                return
            if self.lockstep:
                if server_time and t_ns >= self.clock_ns:
                    self.clock_ns = t_ns
                    broadcast(t_ns)
                log(data, log_time=t_ns)
            else:
                log(data, log_time=info.get('received_timestamp') or time.time_ns())
            forwarded[topic] += 1
        return on_clock

    # -- status, loop ---------------------------------------------------------------------------
    def _ok_message(self) -> str:
        return (f'serving ws://{self.cfg.host}:{self.port}: {sum(self.forwarded.values())} '
                f'messages, {self.client_subscriptions} client subscriptions')

    def _values(self) -> dict[str, Any]:
        return {'port': self.port, 'client_subscriptions': self.client_subscriptions,
                **self.forwarded}

    def run(self) -> None:
        enter_loop(self, self.common, True)
        period = self.cfg.time_period_s
        next_time = time.monotonic()
        failed = True
        try:
            while running():
                if not self.lockstep:
                    now = time.monotonic()
                    if now >= next_time:
                        self.server.broadcast_time(time.time_ns())
                        next_time = now + period
                    self.loop.spin_once(max(0.0, min(0.1, next_time - time.monotonic())))
                else:
                    self.loop.spin_once(0.1)
            failed = False
        finally:
            self.status.finish(f'stopped: {sum(self.forwarded.values())} messages served',
                               failed)

    def close(self) -> None:
        self.server.stop()


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(LiveNode, args)


if __name__ == '__main__':
    main()
