"""``EwbNode``: what every EWB node does, once - parameters, hot subscriptions, diagnostics.

A node subclasses it, passes its configuration dataclasses (their fields with
:func:`ewb_runtime.parameters.param` metadata become its ROS parameters), subscribes its hot
inputs through :meth:`EwbNode.subscribe_hot` with one named handler each, and implements
:meth:`EwbNode.serve` (the loop, run in the main thread). Diagnostics: one status named by the
node's fully qualified name, ``hardware_id`` from the ``corner_id`` parameter, counters as
values, the level and message from a :class:`~ewb_runtime.status.StatusBoard`; published every
second from a steady-clock timer (sim time may stand still) and at once when the level rises.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node

from ewb_msgs_py import interface as ifc
from ewb_runtime.parameters import ParamSpec, declare_parameters, fmt_value, param, specs_of
from ewb_runtime.process import running
from ewb_runtime.realtime import hold_cpu_latency, quiet_gc, request_realtime_priority
from ewb_runtime.status import Level, StatusBoard
from ewb_runtime.take_loop import Handler, TakeLoop

__all__ = ['EwbNode', 'CommonConfig', 'Level', 'resolve_name', 'READERS_PREFIX',
           'WRITERS_PREFIX']

STATUS_PERIOD_S = 1.0
#: Why the realtime nodes never query the graph: rclpy holds the GIL through
#: get_publishers_info_by_topic, which waits on DDS discovery - measured here, a node joining
#: the graph stalled a realtime plant 174 ms (188 periods overrun) and its controller 333 ms.
#: In realtime a second writer is found by its samples instead (source tag and publication
#: sequence, ewb_runtime.guards.SourceGate), which names it as well; lockstep has no deadline
#: and also checks the graph, which names a writer that has sent nothing yet.
GRAPH_CHECK_NOTE = 'graph queries hold the GIL during discovery'
#: How long a stopping node waits for its readers to acknowledge what it wrote, s. Readers of
#: nodes that stop in order unregister at once and are not waited for (measured: a plant and a
#: controller stopping together exit in 0.6 s); a reader whose process was killed is waited
#: for the whole time (3.1 s) - only after a fault.
FLUSH_TIMEOUT_S = 3.0
#: A repeated event (the same key at the same level) wakes the executor thread for its log line
#: at most this often, s; every occurrence is still counted and the status carries the latest.
#: Why: a rogue writer at 1 kHz woke the executor 1000 times/s, whose Python spin competed with
#: the 1 kHz loop for the GIL - the flood made the plant late (300 late periods in 4 s, one
#: fail-safe release) although every sample was refused.
EVENT_NOTIFY_S = 1.0
#: Status value prefix: ``readers:<topic>`` is how many readers this node's writer on
#: ``<topic>`` has matched. DDS matching is one-sided: a reader that the graph (or the reader
#: itself) already knows can still be unknown to the writer, and what the writer sends before
#: it knows the reader never reaches it beyond the writer's history. Only the writer can say
#: when it reaches everyone, so each node says it - at once on every match or unmatch (the
#: middleware's matched event) - and a launcher starts a run when every writer reaches every
#: reader (ewb-bringup: no demand lost by a recorder matched late).
READERS_PREFIX = 'readers:'
#: And ``writers:<topic>``: how many writers this node's reader on ``<topic>`` has matched.
#: Both sides must have matched before a sample gets through: a writer that knows a reader
#: sends to it, but a reader drops what comes from a writer it does not know yet, and gets
#: only the writer's history (the demand's: 100 samples) once it does.
WRITERS_PREFIX = 'writers:'
#: A node whose readers must not miss the start (the recorder) calls :meth:`EwbNode.poll_writers`
#: from its loop: reported on change, at most this often, s. Not the middleware's matched event
#: for readers: here it stayed ready once fired and kept the executor thread spinning (a 0.2 s
#: lockstep run took 3-10 s).
WRITERS_POLL_S = 0.05
#: Writers not reported: the middleware's own and the diagnostics themselves.
_UNREPORTED = ('/rosout', '/parameter_events')


@dataclasses.dataclass(frozen=True)
class CommonConfig:
    corner_id: str = dataclasses.field(default='', metadata=param(
        "hardware_id of this node's diagnostics; empty: the namespace, or ewb_corner_module "
        'without one.'))
    realtime_priority: int = dataclasses.field(default=0, metadata=param(
        'SCHED_FIFO priority of the loop thread (its middleware threads one below); 0: normal '
        'scheduling. Needs root or CAP_SYS_NICE.', range=(0, 98)))
    cpu_latency_us: int = dataclasses.field(default=-1, metadata=param(
        'The CPU wake-up latency asked of the kernel while the loop runs (PM QoS, '
        '/dev/cpu_dma_latency), us; 0 keeps idle CPUs polling instead of halting; -1: no '
        'request. Needs root.', range=(-1, 1_000_000)))
    status_clear_s: float = dataclasses.field(default=2.0, metadata=param(
        'A WARN/ERROR clears this long after its cause is gone, s.', range=(0.0, 3600.0)))


def _matched(entities: Iterable[Any], count: Any, skip: tuple[str, ...]) -> dict[str, int]:
    out = {}
    for entity in list(entities):
        try:
            topic = entity.topic_name
            if topic not in _UNREPORTED and topic not in skip:
                out[topic] = count(entity)
        except Exception:  # noqa: BLE001 - an entity being destroyed at exit
            pass
    return out


def _fqn(name: str, namespace: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'


def resolve_name(name: str, namespace: str) -> str:
    """A node name as a fully qualified one: relative names resolve in ``namespace``."""
    if not name or name.startswith('/'):
        return name
    return _fqn(name, namespace)


class EwbNode(Node):
    """Base of the EWB nodes; see the module docstring."""

    def __init__(self, default_name: str, specs: Iterable[ParamSpec]) -> None:
        super().__init__(default_name)
        self.values = declare_parameters(self, [*specs_of(CommonConfig), *specs],
                                         self.validate, self._apply)
        self.loop = TakeLoop(self)
        self.identity = self.get_fully_qualified_name()
        ns = self.get_namespace().strip('/')
        self.hardware_id = self.values['corner_id'] or ns or 'ewb_corner_module'
        self.status = StatusBoard(self.values['status_clear_s'])
        # The loop thread and the executor thread (timers, services) both report.
        self._status_lock = threading.RLock()
        self._pending_logs: list[tuple[str, str]] = []
        self._publish_pending = False
        self.counts: dict[str, int] = {}
        self.stopped = False
        self.pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(STATUS_PERIOD_S, self.publish_status, clock=self.steady)
        self._status_guard = self.create_guard_condition(self._flush_status)
        self._event_notified: dict[str, float] = {}
        self._final_sent = False
        self._writers_polled = 0.0
        self._writers_seen: dict[str, int] = {}

    @classmethod
    def parameter_specs(cls) -> list[ParamSpec]:
        """The node's own parameters (besides :class:`CommonConfig`'s); a node overrides it."""
        return []

    @classmethod
    def parameter_help(cls) -> str:
        """Every parameter with its default, range and description (``--help``)."""
        lines = []
        for spec in [*specs_of(CommonConfig), *cls.parameter_specs()]:
            limits = (f' [{spec.range[0]:.12g}, {spec.range[1]:.12g}]' if spec.range
                      else f' {{{", ".join(spec.choices)}}}' if spec.choices else '')
            when = 'at start' if spec.read_only else 'also at runtime'
            default = fmt_value(spec.default) or "''"
            lines.append(f'  {spec.name} (default {default}{limits}; {when})\n'
                         f'      {spec.description}')
        return '\n'.join(lines)

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any,
                         **kwargs: Any) -> Any:
        """As rclpy's, and every match or unmatch of a reader publishes the status soon
        (its ``readers:<topic>`` values, see :data:`READERS_PREFIX`)."""
        if 'event_callbacks' in kwargs:
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        try:
            return super().create_publisher(
                msg_type, topic, qos_profile,
                event_callbacks=PublisherEventCallbacks(matched=self._on_matched), **kwargs)
        except UnsupportedEventTypeError:
            # A middleware without matched events: the 1 s status still carries the counts.
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    def _on_matched(self, info: Any) -> None:
        # Node.__init__ creates its parameter-events writer before this class is ready, and
        # after the final status nothing is published (peers stopping beside us unmatch).
        # Not throttled: discovery events come at the pace of participants joining and
        # leaving, and requests that find the executor busy coalesce into one publish.
        if getattr(self, '_status_guard', None) is None or self._final_sent:
            return
        self.request_status()

    def poll_writers(self) -> None:
        """Publish the status soon if a reader's matched writers changed (rate-limited)."""
        now = time.monotonic()
        if now < self._writers_polled + WRITERS_POLL_S:
            return
        self._writers_polled = now
        current = self.writers()
        if current != self._writers_seen:
            self._writers_seen = current
            self.request_status()

    def writers(self) -> dict[str, int]:
        """Writers matched by each of this node's readers, by resolved topic."""
        return _matched(self.subscriptions, lambda sub: sub.get_publisher_count(), ())

    def readers(self) -> dict[str, int]:
        """Readers matched by each of this node's writers, by resolved topic."""
        return _matched(self.publishers, lambda pub: pub.get_subscription_count(),
                        (self.pub_diag.topic_name,))

    # -- parameters (overridden by the nodes) ---------------------------------------------------
    def validate(self, values: dict[str, Any]) -> None:
        """Raise ValueError to refuse a set of values (at start or at a runtime change)."""

    def apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        """An accepted runtime change."""

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        self.values.update(changed)
        self.apply(values, changed)
        self.get_logger().info(f'parameters changed: {changed}')

    # -- inputs ---------------------------------------------------------------------------------
    def subscribe_hot(self, msg_type: Any, topic: str, qos: Any, handler: Handler,
                      raw: bool = True) -> Any:
        """A subscription served by the node's take loop (not by its executor)."""
        return self.loop.subscribe(msg_type, topic, qos, handler, raw)

    def check_writers(self, topic: str, bound: str, key: str) -> None:
        """A second writer on an input topic is an ERROR naming every writer's node; ``bound``
        is the node whose samples are obeyed (empty: none bound yet).

        A graph query: lockstep only (see :data:`GRAPH_CHECK_NOTE`).
        """
        infos = self.get_publishers_info_by_topic(topic)
        nodes = sorted({_fqn(i.node_name, i.node_namespace) for i in infos})
        others = [n for n in nodes if n != bound]
        if len(infos) > 1 and (others or len(nodes) == 1):
            twice = ' (twice the same name)' if len(nodes) == 1 else ''
            self.set_state(key, Level.ERROR,
                           f'{len(infos)} writers on {topic}: {", ".join(nodes)}{twice}; only '
                           f'{bound or "the first"} is obeyed, the others are dropped')
        else:
            self.resolve_state(key, f'one writer on {topic} again')

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    # -- diagnostics ----------------------------------------------------------------------------
    def now_s(self) -> float:
        """Steady-clock seconds, the time base of the status board."""
        return time.monotonic()

    # The loop thread only records what happened; building and publishing the status message
    # and the log line (a /rosout publish) happen on the executor's thread, woken by a guard
    # condition: measured, doing them in a 1 kHz loop cost a period now and then (a command
    # 20 ms late after the first refused sample), which the driver's watchdog takes as a fault.
    def _notify(self, log: tuple[str, str] | None, publish: bool) -> None:
        with self._status_lock:
            if log is not None and len(self._pending_logs) < 100:
                self._pending_logs.append(log)
            self._publish_pending = self._publish_pending or publish
        self._status_guard.trigger()

    def _flush_status(self) -> None:
        with self._status_lock:
            logs, self._pending_logs = self._pending_logs, []
            publish, self._publish_pending = self._publish_pending, False
        if publish:
            self.publish_status()
        logger = self.get_logger()
        # One call line per severity: rclpy keys its logging state by the calling line and
        # refuses a line whose severity changes.
        for severity, text in logs:
            if severity == 'warn':
                logger.warn(text, throttle_duration_sec=1.0)
            elif severity == 'error':
                logger.error(text)
            else:
                logger.info(text)

    def request_status(self) -> None:
        """Publish the status soon (from the executor's thread)."""
        self._notify(None, True)

    def event(self, key: str, level: Level, message: str, counter: str | None = None) -> None:
        """Report something that happened (a refused sample...): counted, logged, published."""
        if counter:
            self.count(counter)
        now = time.monotonic()
        with self._status_lock:
            urgent = self.status.event(key, level, message, self.now_s())
            last = self._event_notified.get(key)
            if not urgent and last is not None and now - last < EVENT_NOTIFY_S:
                return
            self._event_notified[key] = now
        if urgent and level >= Level.ERROR:
            # As for a state: a new ERROR is published from this thread at once.
            self.publish_status()
            self._notify(('error', message), False)
        else:
            self._notify(('warn', message), urgent)

    def set_state(self, key: str, level: Level, message: str) -> None:
        """A condition that holds until :meth:`resolve_state`; published at once if new."""
        with self._status_lock:
            changed = self.status.set(key, level, message, self.now_s())
        if not changed:
            return
        if level >= Level.ERROR:
            # A new ERROR is the one report that cannot wait for the executor thread (measured
            # 3-6 ms to wake it under load, against a budget of one period): published here,
            # once per transition; its log line still goes through the executor.
            self.publish_status()
            self._notify(('error', message), False)
        else:
            self._notify(('warn', message), True)

    def resolve_state(self, key: str, message: str) -> None:
        with self._status_lock:
            resolved = self.status.resolve(key, message, self.now_s())
        if resolved:
            self._notify(('info', message), True)

    def ok_message(self) -> str:
        """The message while nothing is wrong."""
        return 'running'

    def status_values(self) -> dict[str, Any]:
        """Values published with every status besides the counters."""
        return {}

    def publish_status(self, level: Level | None = None, message: str | None = None) -> None:
        if self._final_sent and (level is None or message is None):
            return                      # the final "stopped" status is the last word
        if level is None or message is None:
            with self._status_lock:
                level, message = self.status.summary(self.now_s(), self.ok_message())
        values: dict[str, Any] = dict(self.counts)
        # This process' own stalls, excused from its input timeouts (ewb_runtime.run_clock).
        clock = self.loop.clock
        values['own_stalls'] = clock.stalls
        if clock.stalls:
            values['own_stall_max_ms'] = round(clock.longest_s * 1e3, 3)
        values.update(self.status_values())
        values.update({READERS_PREFIX + t: n for t, n in self.readers().items()})
        # What poll_writers last saw (nodes that do not poll report no writers).
        values.update({WRITERS_PREFIX + t: n for t, n in self._writers_seen.items()})
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level.as_byte(), name=self.identity, message=message,
                              hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=fmt_value(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub_diag.publish(arr)

    # -- the loop -------------------------------------------------------------------------------
    def enter_loop(self, realtime: bool) -> None:
        """For the calling (loop) thread, once start-up is done: in realtime SCHED_FIFO at
        ``realtime_priority`` for the process' threads; in either mode the CPU latency request
        of ``cpu_latency_us`` and the quiet collector (:mod:`ewb_runtime.realtime`)."""
        if realtime:
            request_realtime_priority(self.get_logger(), self.values['realtime_priority'])
        hold_cpu_latency(self.get_logger(), self.values['cpu_latency_us'])
        quiet_gc()

    def serve(self) -> None:
        """The node's loop (main thread); returns when :func:`running` turns false."""
        while running():
            self.loop.spin_once(0.1)

    def stop_message(self) -> str:
        return 'stopped'

    def run(self) -> None:
        failed = True
        try:
            self.serve()
            failed = False
        finally:
            self.stopped = True
            self._flush_status()
            if not failed:
                # The last word, as a stop (never as a fault): final counters for whoever
                # checks a recording against them.
                self.publish_status(Level.OK, self.stop_message())
                # Nothing after it: peers that stop at the same time unmatch our writers, and
                # each unmatch would publish the ordinary summary ("running") after "stopped".
                self._final_sent = True
            self.flush_outputs(FLUSH_TIMEOUT_S)

    def flush_outputs(self, timeout_s: float) -> None:
        """Wait (bounded) until every reliable reader has acknowledged what this node wrote.

        A writer's unacknowledged samples die with its process: a recorder that a loaded
        machine has starved would otherwise lose the end of a run.
        """
        deadline = time.monotonic() + timeout_s
        for pub in list(self.publishers):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - a publisher being destroyed at exit
                pass

    def close(self) -> None:
        """Release resources before the node is destroyed (process exit)."""
