"""A monotonic clock that stops while this process itself could not run.

Why: a timeout on a peer's silence - the plant's command watchdog, the controller's encoder and
demand timeouts - is meant to measure how long the peer has had the chance to speak. On this VM
both vCPUs stall together for 5-80 ms at times (the bench's probes, one pinned to each CPU, see
them, with no steal time reported), and every process is frozen at once. On resume each process
read the stall as its peer's silence: the plant found its last command older than its 10 ms
timeout before the controller had answered the first sample after the stall, and released the
brake; the controller found the encoder silent for 87 ms after an 81 ms stall. Every ERROR
onset of the bench's realtime runs (5 of 5) followed such a stall, and tests/test_faults.py
makes one (every node stopped at once for 80 ms, resumed a few ms apart: a release each time
without this clock, none with it).

:class:`ewb_runtime.take_loop.TakeLoop` ticks its clock each time its wait returns, before any
handler runs, with the wait it asked as the time it may be away; a gap between two wake-ups
beyond that by at least ``min_stall_s`` is the process' own stall (in the wait or in the loop's
work between two waits). It is counted and taken out of :meth:`RunClock.now`, so a peer's
silence is judged on the time this process was able to hear it, and whatever the handlers stamp
after a stall is already on the clock without it. A peer that stalls alone is still timed out in
full: its stall is not ours. What a stall costs here is a late judgement: a peer that died
during our own stall is timed out that much later - time in which this process could not have
acted either.

Gaps shorter than ``min_stall_s`` are never excused: a loop that is merely late every period (an
overloaded machine) keeps the full wall-clock timeouts.
"""

from __future__ import annotations

import time
from typing import Callable

__all__ = ['RunClock', 'MIN_STALL_S']

#: The shortest gap excused as a stall: the bench counts the machine's stalls from 5 ms, and a
#: shorter one cannot by itself trip the 10 ms command timeout.
MIN_STALL_S = 0.005


class RunClock:
    """Monotonic seconds minus this process' own stalls (see the module docstring)."""

    def __init__(self, min_stall_s: float = MIN_STALL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.min_stall_s = min_stall_s
        self._clock = clock
        self._last: float | None = None
        self.stalled_s = 0.0           #: total excused
        self.stalls = 0                #: gaps excused
        self.longest_s = 0.0           #: the longest gap excused

    def tick(self, allowed_s: float, monotonic_s: float | None = None) -> float:
        """A wake-up (at ``monotonic_s``, default now): the time since the last tick beyond
        ``allowed_s`` (the longest the loop may legitimately be away: the wait it asked) is a
        stall if it is at least ``min_stall_s``. Returns :meth:`now`."""
        t = self._clock() if monotonic_s is None else monotonic_s
        if self._last is not None:
            excess = t - self._last - allowed_s
            if excess >= self.min_stall_s:
                self.stalled_s += excess
                self.stalls += 1
                self.longest_s = max(self.longest_s, excess)
        self._last = t
        return t - self.stalled_s

    def now(self) -> float:
        return self._clock() - self.stalled_s

    def at(self, monotonic_s: float) -> float:
        """``monotonic_s`` (a time.monotonic() reading) on this clock, with the stalls so far."""
        return monotonic_s - self.stalled_s
