"""A monotonic clock that stops while this process itself could not run.

Why: a timeout on a peer's silence - the plant's command watchdog, the controller's encoder and
demand timeouts - is meant to measure how long the peer has had the chance to speak. On this VM
both vCPUs stall together for 5-100 ms at times (the bench's probes, one pinned to each CPU, see
them, with no steal time reported), and every process is frozen at once. On resume each process
read the stall as its peer's silence: the plant found its last command older than its 10 ms
timeout before the controller had answered the first sample after the stall, and released the
brake; the controller found the encoder silent for 87 ms after an 81 ms stall. Every ERROR
onset of the bench's realtime runs (5 of 5) followed such a stall, and tests/test_faults.py
makes one (every node stopped at once for 80 ms while the loops wait, resumed a few ms apart:
a release on a command 83-90 ms old each time without this clock; with it the stall is never
held against the peer).

:class:`ewb_runtime.take_loop.TakeLoop` reports every wait it makes, before any handler runs:
a wait that returned later than it asked, by at least ``min_stall_s``, means the process was
not run - the machine stalled, or the process was stopped or starved. That lateness is counted
and taken out of :meth:`RunClock.now`, so a peer's silence is judged on the time this process
was able to hear it, and whatever the handlers stamp afterwards is already on the clock without
it. Only waits: time spent in the loop's own work - a step, a publish that the middleware holds
back (a stopped reader can block a writer's publish, README), a lock - is never taken out,
since a peer can cause it. A machine stall that lands in the work rather than in a wait is
therefore not left out (the loops wait most of each period), and the clock never goes back:
what is taken out lies inside a wait, when the loop stamps nothing.

One way round that remains: the wait releases the GIL and takes it back before it returns, so
a wait also ends late while another thread of the process holds the GIL - and rclpy holds it
through a publish. The executor thread's /diagnostics publish, held back by a reader stopped
for over a second (README, real-time limits), would be left out as the loop's own stall. No
single fault of a control peer does that (neither the plant nor the controller reads
/diagnostics); a stopped recorder or monitor does, and then only delays a judgement the loop
could not have made meanwhile (it had no GIL).

A peer that stalls alone is still timed out in full: its stall is not ours. What a stall costs
is a late judgement: a peer that died during our own stall is timed out that much later - time
in which this process could not have acted either. A process denied its real-time priority
(normal scheduling) may wake 5 ms or more late on a loaded machine; those wake-ups are left out
too, and counted.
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
        self.stalled_s = 0.0           #: total excused
        self.stalls = 0                #: gaps excused
        self.longest_s = 0.0           #: the longest gap excused

    def waited(self, asked_s: float, entered_s: float, woke_s: float) -> float:
        """A wait for ``asked_s`` that began at ``entered_s`` returned at ``woke_s``
        (time.monotonic() readings): lateness of ``min_stall_s`` or more is a stall of this
        process, left out from now on. Returns :meth:`now`."""
        late = woke_s - entered_s - asked_s
        if late >= self.min_stall_s:
            self.stalled_s += late
            self.stalls += 1
            self.longest_s = max(self.longest_s, late)
        return woke_s - self.stalled_s

    def now(self) -> float:
        return self._clock() - self.stalled_s

    def at(self, monotonic_s: float) -> float:
        """``monotonic_s`` (a time.monotonic() reading) on this clock, with the stalls so far."""
        return monotonic_s - self.stalled_s
