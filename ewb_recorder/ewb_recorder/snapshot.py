"""Snapshot recording: the last seconds of every topic in a bounded ring, and what triggers a
write of it (plain Python: no rclpy, no I/O; the recorder node drives it).

* :class:`SnapshotRing` keeps the serialized messages of the last ``seconds`` (by log time, the
  receive time; plus ``margin_s``, default :data:`MARGIN_S`, because an event is seen late: its
  message is taken after others that DDS received after it, so by then the newest log time
  is ahead of the event's) and never more than ``max_bytes`` of accounted memory: each entry
  counts its
  payload plus :data:`ENTRY_OVERHEAD_BYTES` for the Python objects that hold it (a tuple, two
  ints, a bytes header, a deque slot: 193 bytes measured with tracemalloc on CPython 3.11). The
  byte bound is hard: the oldest entries go first, and a window that lost entries to it is
  reported as truncated.
* :class:`LevelTrigger` turns diagnostics into events: a status whose level *rises into* one of
  the trigger levels (OK -> ERROR, WARN -> ERROR) is an event; the same status repeating its
  ERROR every second is not, so one fault is one snapshot.
* :class:`Snapshotter` holds at most one pending snapshot: an event at ``t`` asks for
  ``[t - seconds, t + post_event_s]``; the ring keeps everything from ``t - seconds`` on while
  the post-event seconds are collected, and further events in that time join the same snapshot
  (their causes are listed with it).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Iterable, Iterator

__all__ = ['ENTRY_OVERHEAD_BYTES', 'MARGIN_S', 'Entry', 'SnapshotRing', 'LevelTrigger', 'Snapshot',
           'Snapshotter', 'LEVEL_NAMES', 'parse_levels', 'parse_names']

#: Accounted bytes of one ring entry besides its payload (see the module docstring).
ENTRY_OVERHEAD_BYTES = 200
#: Kept beyond ``seconds``: how far behind its newest message a recorder may take an event.
MARGIN_S = 1.0
#: diagnostic_msgs/DiagnosticStatus levels by name.
LEVEL_NAMES = {'OK': 0, 'WARN': 1, 'ERROR': 2, 'STALE': 3}

#: (log_ns, publish_ns, topic, cdr bytes)
Entry = tuple[int, int, str, bytes]


def _seconds(name: str, value: float, minimum: float = 0.0, strict: bool = True) -> float:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and (
        value > minimum if strict else value >= minimum)
    if not ok:
        raise ValueError(f'{name}={value!r}: must be a finite number of seconds '
                         f'{">" if strict else ">="} {minimum:g}')
    return float(value)


class SnapshotRing:
    """The last ``seconds`` of messages, at most ``max_bytes`` accounted (see module docstring).

    Parameters
    ----------
    seconds : float
        Span kept behind the newest log time, s (> 0).
    max_bytes : int
        Hard bound on the accounted bytes (> 0).
    margin_s : float
        Kept beyond ``seconds`` for an event seen late, s (>= 0).
    """

    def __init__(self, seconds: float, max_bytes: int, margin_s: float = MARGIN_S) -> None:
        self.span_ns = int(_seconds('snapshot_s', seconds) * 1e9)
        self.margin_ns = int(_seconds('margin_s', margin_s, strict=False) * 1e9)
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes <= 0:
            raise ValueError(f'snapshot_max_bytes={max_bytes!r}: must be a positive number of '
                             'bytes')
        self.max_bytes = max_bytes
        self._entries: collections.deque[Entry] = collections.deque()
        self.bytes = 0                 #: accounted bytes held now
        self.peak_bytes = 0            #: the most ever held
        self.newest_ns = 0
        #: Entries are kept from here on whatever their age (a pending snapshot's start).
        self.hold_from_ns: int | None = None
        #: Log time of the newest entry the byte bound evicted (0: none yet).
        self.byte_evicted_until_ns = 0
        self.evicted_for_bytes = 0     #: entries dropped by the byte bound, ever

    def __len__(self) -> int:
        return len(self._entries)

    def __iter__(self) -> Iterator[Entry]:
        return iter(self._entries)

    @property
    def oldest_ns(self) -> int | None:
        return self._entries[0][0] if self._entries else None

    def append(self, log_ns: int, publish_ns: int, topic: str, data: bytes) -> None:
        """Add one message (in arrival order) and evict what is too old or too much."""
        entries = self._entries
        entries.append((log_ns, publish_ns, topic, data))
        self.bytes += len(data) + ENTRY_OVERHEAD_BYTES
        if log_ns > self.newest_ns:
            self.newest_ns = log_ns
        floor = self.newest_ns - self.span_ns - self.margin_ns
        if self.hold_from_ns is not None and self.hold_from_ns < floor:
            floor = self.hold_from_ns
        while entries[0][0] < floor:
            self._evict()
        while self.bytes > self.max_bytes:
            old = self._evict()
            self.evicted_for_bytes += 1
            if old[0] > self.byte_evicted_until_ns:
                self.byte_evicted_until_ns = old[0]
        if self.bytes > self.peak_bytes:
            self.peak_bytes = self.bytes

    def _evict(self) -> Entry:
        old = self._entries.popleft()
        self.bytes -= len(old[3]) + ENTRY_OVERHEAD_BYTES
        return old

    def window(self, start_ns: int, end_ns: int) -> list[Entry]:
        """Entries with ``start_ns <= log_ns <= end_ns``, in arrival order."""
        return [e for e in self._entries if start_ns <= e[0] <= end_ns]

    def clear(self) -> None:
        self._entries.clear()
        self.bytes = 0


def parse_levels(text: str) -> frozenset[int]:
    """``'ERROR'`` or ``'WARN,ERROR'`` -> level numbers; ValueError naming a bad one."""
    names = [t.strip().upper() for t in text.split(',') if t.strip()]
    if not names:
        raise ValueError(f'trigger_levels={text!r}: name at least one of WARN, ERROR, STALE')
    out = set()
    for n in names:
        if n not in LEVEL_NAMES or n == 'OK':
            raise ValueError(f'trigger_levels={text!r}: {n!r} is not one of WARN, ERROR, STALE')
        out.add(LEVEL_NAMES[n])
    return frozenset(out)


def parse_names(text: str) -> frozenset[str]:
    """Comma list of status names (node FQNs); empty: every name."""
    return frozenset(t.strip() for t in text.split(',') if t.strip())


class LevelTrigger:
    """An event when a status rises into a trigger level (see the module docstring).

    ``names`` empty: every status counts; ``ignore`` is never an event (the recorder's own).
    """

    def __init__(self, levels: Iterable[int], names: Iterable[str] = (),
                 ignore: Iterable[str] = ()) -> None:
        self.levels = frozenset(levels)
        self.names = frozenset(names)
        self.ignore = frozenset(ignore)
        self._last: dict[str, int] = {}

    def observe(self, name: str, level: int) -> bool:
        """One status seen; True when it is an event."""
        if name in self.ignore or (self.names and name not in self.names):
            return False
        before = self._last.get(name, 0)
        self._last[name] = level
        return level in self.levels and before not in self.levels


@dataclasses.dataclass
class Snapshot:
    """A snapshot to write: its window, what caused it, and whether the byte bound cut it."""

    event_ns: int
    start_ns: int
    end_ns: int
    trigger: str                      #: 'diagnostics' or 'service'
    causes: list[str]
    entries: list[Entry] = dataclasses.field(default_factory=list)
    truncated: bool = False

    @property
    def cause(self) -> str:
        return self.causes[0]


class Snapshotter:
    """A ring and at most one pending snapshot (see the module docstring).

    Parameters
    ----------
    seconds, max_bytes
        As :class:`SnapshotRing`.
    post_event_s : float
        Seconds after a diagnostics event that belong to its snapshot (>= 0).
    """

    def __init__(self, seconds: float, max_bytes: int, post_event_s: float,
                 margin_s: float = MARGIN_S) -> None:
        self.ring = SnapshotRing(seconds, max_bytes, margin_s)
        self.post_ns = int(_seconds('post_event_s', post_event_s, strict=False) * 1e9)
        self.pending: Snapshot | None = None
        self.absorbed = 0             #: events that joined a pending snapshot

    def event(self, now_ns: int, cause: str, trigger: str = 'diagnostics',
              post: bool = True) -> Snapshot:
        """An event at ``now_ns``; returns the pending snapshot it started or joined."""
        if self.pending is not None:
            self.pending.causes.append(cause)
            self.absorbed += 1
            return self.pending
        start = now_ns - self.ring.span_ns
        self.pending = Snapshot(now_ns, start, now_ns + (self.post_ns if post else 0),
                                trigger, [cause])
        self.ring.hold_from_ns = start
        return self.pending

    def due(self, now_ns: int) -> Snapshot | None:
        """The pending snapshot with its entries once ``now_ns`` has passed its end."""
        snap = self.pending
        if snap is None or now_ns < snap.end_ns:
            return None
        self.pending = None
        self.ring.hold_from_ns = None
        snap.entries = self.ring.window(snap.start_ns, snap.end_ns)
        # Evictions go in arrival order: one at or after the start cut the window.
        snap.truncated = self.ring.byte_evicted_until_ns >= snap.start_ns
        return snap
