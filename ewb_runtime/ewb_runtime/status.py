"""A node's current truth for /diagnostics: active conditions, cleared when their cause is gone.

Plain Python (no rclpy): the node feeds it events and states with its steady-clock time and
publishes :meth:`StatusBoard.summary`.

* An **event** (a refused sample, a clipped command) raises its level at once; it is cleared
  ``clear_after_s`` after the last occurrence, so a stream of bad samples does not flicker.
* A **state** (encoder silent, demand stale, fail-safe active) holds its level while it is set;
  once resolved it is reported as recovered (WARN) for ``clear_after_s``, then cleared.

Cumulative counters are kept by the node, apart from this: they never clear.
"""

from __future__ import annotations

import dataclasses
import enum

__all__ = ['Level', 'Condition', 'StatusBoard']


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


class StatusBoard:
    """Active WARN/ERROR conditions of one node, keyed by cause."""

    def __init__(self, clear_after_s: float = 2.0) -> None:
        if not clear_after_s >= 0.0:
            raise ValueError(f'clear_after_s={clear_after_s!r}: must be >= 0')
        self.clear_after_s = float(clear_after_s)
        self._conditions: dict[str, Condition] = {}

    def event(self, key: str, level: Level, message: str, now_s: float) -> bool:
        """Something bad happened now. True when it must be published now: the node's
        summary level rose, or an ERROR of a new kind began (a second fault while the first is
        still reported is news too)."""
        before = self.level(now_s)
        c = self._conditions.get(key)
        # (level() above dropped the expired conditions)
        new = c is None or c.resolved_s is not None or c.level < Level.ERROR
        if c is None or c.resolved_s is not None:
            self._conditions[key] = Condition(key, level, message, now_s, now_s, False)
        else:
            c.level, c.message, c.last_s = max(c.level, level), message, now_s
        return self.level(now_s) > before or (new and level >= Level.ERROR)

    def set(self, key: str, level: Level, message: str, now_s: float) -> bool:
        """A state holds from now until :meth:`resolve`. True when the level or message changed."""
        c = self._conditions.get(key)
        changed = c is None or c.resolved_s is not None or c.level != level \
            or c.message != message
        if c is None or c.resolved_s is not None:
            self._conditions[key] = Condition(key, level, message, now_s, now_s, True)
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
