"""A node's current truth for /diagnostics: active conditions, cleared when their cause is gone.

Plain Python (no rclpy): the node feeds it events and states with its steady-clock time and
publishes :meth:`StatusBoard.summary`.

* An **event** (a refused sample, a clipped command) raises its level at once; it is cleared
  ``clear_after_s`` after the last occurrence, so a stream of bad samples does not flicker.
* A **state** (encoder silent, demand stale, fail-safe active) holds its level while it is set;
  once resolved it is reported as recovered (WARN) for ``clear_after_s``, then cleared.

Cumulative counters are kept by the node, apart from this: they never clear.

The supervision cores (the plant's, the controller's) report through :class:`EventSink`: the
node's status reporter on ROS, :class:`EventLog` offline. Every report carries ``at_s``, the
time of the node's own supervision (simulated time in lockstep and offline): the first time a
condition reached ERROR is kept as its *onset* (:attr:`StatusBoard.onsets`), the figure a fault
test compares between an offline run and a lockstep one.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Protocol

__all__ = ['Level', 'Condition', 'StatusBoard', 'EventSink', 'EventLog', 'Report']


class Level(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3

    def as_byte(self) -> bytes:
        return bytes([int(self)])


@dataclasses.dataclass
class Condition:
    key: str
    level: Level
    message: str
    since_s: float
    last_s: float
    state: bool                 #: a state (held until resolved) rather than an event
    resolved_s: float | None = None
    at_s: float = math.nan      #: when it began, in the node's supervision time


class StatusBoard:
    """Active WARN/ERROR conditions of one node, keyed by cause."""

    def __init__(self, clear_after_s: float = 2.0) -> None:
        if not clear_after_s >= 0.0:
            raise ValueError(f'clear_after_s={clear_after_s!r}: must be >= 0')
        self.clear_after_s = float(clear_after_s)
        self._conditions: dict[str, Condition] = {}
        #: The first time (supervision time) each key reached ERROR; never cleared.
        self.onsets: dict[str, float] = {}

    def _onset(self, key: str, level: Level, at_s: float) -> None:
        if level >= Level.ERROR and key not in self.onsets and math.isfinite(at_s):
            self.onsets[key] = at_s

    def event(self, key: str, level: Level, message: str, now_s: float,
              at_s: float = math.nan) -> bool:
        """Something bad happened now. True when it must be published now: the node's
        summary level rose, or an ERROR of a new kind began (a second fault while the first is
        still reported is news too)."""
        self._onset(key, level, at_s)
        before = self.level(now_s)
        c = self._conditions.get(key)
        # (level() above dropped the expired conditions)
        new = c is None or c.resolved_s is not None or c.level < Level.ERROR
        if c is None or c.resolved_s is not None:
            self._conditions[key] = Condition(key, level, message, now_s, now_s, False,
                                              at_s=at_s)
        else:
            c.level, c.message, c.last_s = max(c.level, level), message, now_s
        return self.level(now_s) > before or (new and level >= Level.ERROR)

    def set(self, key: str, level: Level, message: str, now_s: float,
            at_s: float = math.nan) -> bool:
        """A state holds from now until :meth:`resolve`. True when the level or message changed."""
        self._onset(key, level, at_s)
        c = self._conditions.get(key)
        changed = c is None or c.resolved_s is not None or c.level != level \
            or c.message != message
        if c is None or c.resolved_s is not None:
            self._conditions[key] = Condition(key, level, message, now_s, now_s, True,
                                              at_s=at_s)
        else:
            c.level, c.message, c.last_s = level, message, now_s
        return changed

    def resolve(self, key: str, message: str, now_s: float) -> bool:
        """The state's cause is gone now; True if it was active (publish the recovery now)."""
        c = self._conditions.get(key)
        if c is None or c.resolved_s is not None:
            return False
        c.resolved_s = now_s
        c.level = min(c.level, Level.WARN)
        c.message = message
        return True

    def is_set(self, key: str) -> bool:
        c = self._conditions.get(key)
        return c is not None and c.state and c.resolved_s is None

    def active(self, now_s: float) -> list[Condition]:
        """Conditions still in force at ``now_s``, worst first (expired ones are dropped)."""
        keep = {}
        for key, c in self._conditions.items():
            end = c.resolved_s if c.state else c.last_s
            if end is None or now_s - end < self.clear_after_s:
                keep[key] = c
        self._conditions = keep
        return sorted(keep.values(), key=lambda c: (-int(c.level), c.since_s))

    def level(self, now_s: float) -> Level:
        act = self.active(now_s)
        return act[0].level if act else Level.OK

    def summary(self, now_s: float, ok_message: str) -> tuple[Level, str]:
        """(worst level, its message; others appended) or (OK, ``ok_message``)."""
        act = self.active(now_s)
        if not act:
            return Level.OK, ok_message
        msg = act[0].message
        if len(act) > 1:
            msg += ' | ' + ' | '.join(c.message for c in act[1:])
        return act[0].level, msg


class EventSink(Protocol):
    """Where a supervision core reports (see the module docstring)."""

    def event(self, key: str, level: Level, message: str, counter: str | None = None,
              at_s: float = math.nan) -> None:
        """Something happened (a refused sample...); ``counter`` counted too."""
        ...

    def set_state(self, key: str, level: Level, message: str, at_s: float = math.nan) -> None:
        """A condition that holds until :meth:`resolve_state`."""
        ...

    def resolve_state(self, key: str, message: str, at_s: float = math.nan) -> None:
        ...

    def count(self, key: str, n: int = 1) -> None:
        ...


@dataclasses.dataclass(frozen=True)
class Report:
    """One report to an :class:`EventLog`."""

    at_s: float
    kind: str                  #: 'event', 'state' or 'resolved'
    key: str
    level: Level
    message: str


class EventLog:
    """An :class:`EventSink` that keeps everything (the offline runner's)."""

    def __init__(self) -> None:
        self.reports: list[Report] = []
        self.counts: dict[str, int] = {}
        self.onsets: dict[str, float] = {}
        self._states: set[str] = set()

    def _keep(self, report: Report) -> None:
        self.reports.append(report)
        if report.level >= Level.ERROR and report.key not in self.onsets \
                and math.isfinite(report.at_s):
            self.onsets[report.key] = report.at_s

    def event(self, key: str, level: Level, message: str, counter: str | None = None,
              at_s: float = math.nan) -> None:
        if counter:
            self.count(counter)
        self._keep(Report(at_s, 'event', key, level, message))

    def set_state(self, key: str, level: Level, message: str, at_s: float = math.nan) -> None:
        self._states.add(key)
        self._keep(Report(at_s, 'state', key, level, message))

    def resolve_state(self, key: str, message: str, at_s: float = math.nan) -> None:
        if key in self._states:
            self._states.discard(key)
            self._keep(Report(at_s, 'resolved', key, Level.WARN, message))

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def first(self, key: str, kind: str | None = None) -> Report | None:
        """The first report of ``key`` (of that kind)."""
        for r in self.reports:
            if r.key == key and (kind is None or r.kind == kind):
                return r
        return None
