"""A low-overhead take loop for the hot subscriptions of a node.

Why: rclpy's executors rebuild their wait set in Python for every callback. Measured here, a
two-process ping-pong with executors on both sides reached ~2000 round trips/s (p50 0.49 ms,
p99 0.90 ms); waiting on just the hot subscriptions and taking directly reached ~7600/s (p50
0.09 ms, p99 0.53 ms) - the difference between a 1 kHz loop with headroom and one without.
(rclpy.experimental.EventsExecutor delivered no messages in the same test and spun a core.)

The hot subscriptions are created in a :class:`TakeGroup`, a callback group whose
``can_execute`` is always false, so the node's ordinary executor (parameters, services, timers)
never waits on them or takes their messages; one thread waits on them here and hands every
message to the subscription's own handler. One node per process: a helper node would be renamed
by ``-r __node:=...`` along with the main one.

rclpy 7.1 has no public wait set; this module alone uses ``rclpy``'s ``_rclpy.WaitSet``.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

from ewb_runtime.run_clock import RunClock
from ewb_runtime.signals import on_stop

__all__ = ['TakeGroup', 'TakeLoop', 'Handler']

#: A subscription's handler: the message (or its serialized bytes) and its message info dict
#: (``source_timestamp``, ``received_timestamp``, ``publication_sequence_number``).
Handler = Callable[[Any, dict[str, Any]], None]


class TakeGroup(CallbackGroup):
    """A callback group no executor ever runs: its entities belong to a :class:`TakeLoop`."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


def _noop(_msg: Any) -> None:
    pass


def _noop_guard() -> None:
    pass


class TakeLoop:
    """Wait on a set of subscriptions of ``node`` and dispatch each message to its handler."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.group = TakeGroup()
        self._subs: list[tuple[Subscription, Handler, bool]] = []
        self._wait_set: Any = None
        # A stop request wakes the wait at once (ewb_runtime.signals.on_stop).
        self._stop_guard = node.create_guard_condition(_noop_guard, callback_group=self.group)
        on_stop(self._stop_guard.trigger)
        # Another thread (a parameter change, a service) wakes the wait to be seen at once.
        self._wake_guard = node.create_guard_condition(_noop_guard, callback_group=self.group)
        #: Where the last spin_once spent its time (monotonic): entered, woke, returned - for
        #: the loops' overrun reports.
        self.last_spin = (0.0, 0.0, 0.0)
        #: Monotonic time without this process' own stalls (its waits' lateness, reported before
        #: the handlers run): the clock of the node's input timeouts (ewb_runtime.run_clock).
        self.clock = RunClock()

    def subscribe(self, msg_type: Any, topic: str, qos: Any, handler: Handler,
                  raw: bool = True) -> Subscription:
        """A subscription served by this loop; ``raw`` hands the handler CDR bytes."""
        sub = self._node.create_subscription(msg_type, topic, _noop, qos,
                                             callback_group=self.group, raw=raw)
        self._subs.append((sub, handler, raw))
        self._wait_set = None
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Stop serving ``sub`` and destroy it (the loop's own thread, between two spins)."""
        self._subs = [entry for entry in self._subs if entry[0] is not sub]
        self._wait_set = None
        self._node.destroy_subscription(sub)

    def wake(self) -> None:
        """End the current wait now (from any thread)."""
        self._wake_guard.trigger()

    @property
    def subscriptions(self) -> list[Subscription]:
        return [s for s, _, _ in self._subs]

    def spin_once(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` and handle every message that is ready; returns how many."""
        if not self._subs:                 # rcl refuses to wait on an empty set
            entered = time.monotonic()
            time.sleep(max(0.0, timeout_s))
            self.clock.waited(max(0.0, timeout_s), entered, time.monotonic())
            return 0
        ws = self._wait_set
        if ws is None:
            ws = self._wait_set = _rclpy.WaitSet(len(self._subs), 2, 0, 0, 0, 0,
                                                 self._node.context.handle)
        ws.clear_entities()
        for sub, _, _ in self._subs:
            ws.add_subscription(sub.handle)
        ws.add_guard_condition(self._stop_guard.handle)
        ws.add_guard_condition(self._wake_guard.handle)
        entered = time.monotonic()
        ws.wait(max(0, int(timeout_s * 1e9)))
        woke = time.monotonic()
        self.clock.waited(max(0.0, timeout_s), entered, woke)
        ready = ws.get_ready_entities('subscription')
        if not ready:
            self.last_spin = (entered, woke, woke)
            return 0
        n = 0
        for sub, handler, raw in self._subs:
            if sub.handle.pointer not in ready:
                continue
            take = sub.handle.take_message
            msg_type = sub.msg_type
            while True:
                taken = take(msg_type, raw)
                if taken is None:
                    break
                handler(taken[0], taken[1])
                n += 1
        self.last_spin = (entered, woke, time.monotonic())
        return n
