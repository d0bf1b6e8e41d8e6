"""A node's ``/diagnostics``: one status, published from the right thread at the right time.

One status per node, named by its fully qualified name, ``hardware_id`` its corner, the level
and message from a :class:`~ewb_runtime.status.StatusBoard`, counters and values as key/values.
It is published every second from a steady-clock timer (simulated time may stand still), at once
when the level rises or (in the first seconds) a new reader of it appears, and once more as the
last word when the node stops.

:class:`StatusReporter` is the node's :class:`~ewb_runtime.status.EventSink`: the supervision
cores report through it with their own time (``at_s``: simulated time in lockstep). Every active
condition's ``at_s:<key>`` and every ERROR's first ``onset_s:<key>`` are published with the
status, so a bag's last status holds the figures a fault test compares with an offline run.

Threads: the loop thread only records what happened; building and publishing the status and the
log line (a /rosout publish) happen on the executor's thread, woken by a guard condition -
measured, doing them in a 1 kHz loop cost a period now and then (a command 20 ms late after the
first refused sample). A new ERROR is the exception: published from the reporting thread at
once (waking the executor took 3-6 ms under load, against a budget of one period).

Matching: DDS matching is one-sided, so every writer says how many readers it has matched
(``readers:<topic>``, at once on every match and unmatch) and a node whose readers must not
miss the start (the recorder) polls ``writers:<topic>`` - a launcher starts a run when every
writer reaches every reader.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node

from ewb_msgs_py import interface as ifc
from ewb_runtime.parameters import fmt_value
from ewb_runtime.status import Level, StatusBoard

__all__ = ['StatusReporter', 'READERS_PREFIX', 'WRITERS_PREFIX', 'ONSET_PREFIX', 'AT_PREFIX',
           'FLUSH_TIMEOUT_S']

STATUS_PERIOD_S = 1.0
#: How often, and for how long after the start, a new /diagnostics reader is looked for, s.
EARLY_POLL_S = 0.05
EARLY_POLL_FOR_S = 5.0
#: How long a stopping node waits for its readers to acknowledge what it wrote, s. Readers of
#: nodes that stop in order unregister at once and are not waited for; a reader whose process
#: was killed is waited for the whole time - only after a fault.
FLUSH_TIMEOUT_S = 3.0
#: A repeated event (the same key at the same level) wakes the executor for its log line at most
#: this often, s; every occurrence is still counted. Why: a rogue writer at 1 kHz woke the
#: executor 1000 times/s, whose Python spin competed with the loop for the GIL.
EVENT_NOTIFY_S = 1.0
READERS_PREFIX = 'readers:'
WRITERS_PREFIX = 'writers:'
#: ``onset_s:<key>``: when a condition first reached ERROR (the node's supervision time).
ONSET_PREFIX = 'onset_s:'
#: ``at_s:<key>``: when an active condition began.
AT_PREFIX = 'at_s:'
#: The recorder polls its readers' matches at most this often, s (the matched event for readers
#: stayed ready once fired and kept the executor spinning).
WRITERS_POLL_S = 0.05
_UNREPORTED = ('/rosout', '/parameter_events')


def _matched(entities: Iterable[Any], count: Callable[[Any], int],
             skip: tuple[str, ...]) -> dict[str, int]:
    out = {}
    for entity in list(entities):
        try:
            topic = entity.topic_name
            if topic not in _UNREPORTED and topic not in skip:
                out[topic] = count(entity)
        except Exception:  # noqa: BLE001 - an entity being destroyed at exit
            pass
    return out


class StatusReporter:
    """See the module docstring.

    Parameters
    ----------
    node : Node
        The node whose status this is.
    hardware_id : str
        The status' hardware_id (the corner).
    clear_after_s : float
        A WARN/ERROR clears this long after its cause is gone.
    ok_message : callable
        The message while nothing is wrong.
    values : callable
        Values published with every status (counters included).
    """

    def __init__(self, node: Node, hardware_id: str, clear_after_s: float,
                 ok_message: Callable[[], str], values: Callable[[], dict[str, Any]]) -> None:
        self.node = node
        self.identity = node.get_fully_qualified_name()
        self.hardware_id = hardware_id
        self.board = StatusBoard(clear_after_s)
        self.ok_message = ok_message
        self.values = values
        self.counts: dict[str, int] = {}
        self._lock = threading.RLock()
        self._pending_logs: list[tuple[str, str]] = []
        self._publish_pending = False
        self._event_notified: dict[str, float] = {}
        self._final_sent = False
        self._writers_polled = 0.0
        self._writers_seen: dict[str, int] = {}
        self.pub = node.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, ifc.DIAGNOSTICS_QOS)
        self._guard = node.create_guard_condition(self._flush)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(STATUS_PERIOD_S, self.publish, clock=steady)
        # /diagnostics is volatile: a status published before a reader matched never reaches
        # it, and a launcher starts a run only once it has every node's. For the first
        # seconds a new reader of it (polled) gets a status at once, not at the next tick.
        self._diagnostics_readers = 0
        self._started = time.monotonic()
        self._early = node.create_timer(EARLY_POLL_S, self._early_poll, clock=steady)

    def _early_poll(self) -> None:
        readers = self.pub.get_subscription_count()
        if readers > self._diagnostics_readers:
            self.publish()
        self._diagnostics_readers = readers
        if time.monotonic() - self._started > EARLY_POLL_FOR_S:
            self._early.cancel()

    # -- writers whose matches are reported -----------------------------------------------------
    def publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        """A publisher of the node whose every reader match or unmatch publishes the status."""
        try:
            return self.node.create_publisher(
                msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
                    matched=lambda _info: self._on_matched()))
        except UnsupportedEventTypeError:
            return self.node.create_publisher(msg_type, topic, qos)

    def _on_matched(self) -> None:
        if not self._final_sent:
            self.request()

    def readers(self) -> dict[str, int]:
        return _matched(self.node.publishers, lambda p: p.get_subscription_count(),
                        (self.pub.topic_name,))

    def writers(self) -> dict[str, int]:
        return _matched(self.node.subscriptions, lambda s: s.get_publisher_count(), ())

    def poll_writers(self) -> None:
        """Publish soon if a reader's matched writers changed (rate-limited)."""
        now = time.monotonic()
        if now < self._writers_polled + WRITERS_POLL_S:
            return
        self._writers_polled = now
        current = self.writers()
        if current != self._writers_seen:
            self._writers_seen = current
            self.request()

    # -- the EventSink ------------------------------------------------------------------------
    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def event(self, key: str, level: Level, message: str, counter: str | None = None,
              at_s: float = math.nan) -> None:
        if counter:
            self.count(counter)
        now = time.monotonic()
        with self._lock:
            urgent = self.board.event(key, level, message, now, at_s)
            last = self._event_notified.get(key)
            if not urgent and last is not None and now - last < EVENT_NOTIFY_S:
                return
            self._event_notified[key] = now
        if urgent and level >= Level.ERROR:
            self.publish()
            self._notify(('error', message), False)
        else:
            self._notify(('warn', message), urgent)

    def set_state(self, key: str, level: Level, message: str, at_s: float = math.nan) -> None:
        with self._lock:
            changed = self.board.set(key, level, message, time.monotonic(), at_s)
        if not changed:
            return
        if level >= Level.ERROR:
            self.publish()
            self._notify(('error', message), False)
        else:
            self._notify(('warn', message), True)

    def resolve_state(self, key: str, message: str, at_s: float = math.nan) -> None:
        with self._lock:
            resolved = self.board.resolve(key, message, time.monotonic())
        if resolved:
            self._notify(('info', message), True)

    def info(self, message: str, publish: bool = True) -> None:
        """A log line (from the executor's thread) and, by default, a status soon."""
        self._notify(('info', message), publish)

    # -- publishing -----------------------------------------------------------------------------
    def _notify(self, log: tuple[str, str] | None, publish: bool) -> None:
        with self._lock:
            if log is not None and len(self._pending_logs) < 100:
                self._pending_logs.append(log)
            self._publish_pending = self._publish_pending or publish
        self._guard.trigger()

    def request(self) -> None:
        """Publish the status soon (from the executor's thread)."""
        self._notify(None, True)

    def _flush(self) -> None:
        with self._lock:
            logs, self._pending_logs = self._pending_logs, []
            publish, self._publish_pending = self._publish_pending, False
        if publish:
            self.publish()
        logger = self.node.get_logger()
        # One call line per severity: rclpy keys its logging state by the calling line.
        for severity, text in logs:
            if severity == 'warn':
                logger.warn(text, throttle_duration_sec=1.0)
            elif severity == 'error':
                logger.error(text)
            else:
                logger.info(text)

    def publish(self, level: Level | None = None, message: str | None = None) -> None:
        if self._final_sent and (level is None or message is None):
            return                      # the final status is the last word
        with self._lock:
            if level is None or message is None:
                level, message = self.board.summary(time.monotonic(), self.ok_message())
            active = {c.key: c.at_s for c in self.board.active(time.monotonic())}
            onsets = dict(self.board.onsets)
        values: dict[str, Any] = dict(self.counts)
        values.update(self.values())
        values.update({AT_PREFIX + k: v for k, v in active.items() if math.isfinite(v)})
        values.update({ONSET_PREFIX + k: v for k, v in onsets.items()})
        values.update({READERS_PREFIX + t: n for t, n in self.readers().items()})
        values.update({WRITERS_PREFIX + t: n for t, n in self._writers_seen.items()})
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level.as_byte(), name=self.identity, message=message,
                              hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=fmt_value(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub.publish(arr)

    def finish(self, message: str, failed: bool) -> None:
        """The node's loop ended: what is pending, then (after an orderly stop) the last word,
        then wait (bounded) until every reliable reader has what this node wrote."""
        self._flush()
        if not failed:
            self.publish(Level.OK, message)
            self._final_sent = True
        flush_outputs(self.node, FLUSH_TIMEOUT_S)


def flush_outputs(node: Node, timeout_s: float) -> None:
    """Wait (bounded) until every reliable reader has acknowledged what ``node`` wrote: a
    writer's unacknowledged samples die with its process."""
    deadline = time.monotonic() + timeout_s
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            break
        try:
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # noqa: BLE001 - a publisher being destroyed at exit
            pass
