"""The time a node's supervision runs on, chosen by its pacer (plain Python, no rclpy).

The supervision logic - the driver's command watchdog, the controller's encoder and demand
timeouts, the stamp rules - never asks which mode it runs in: its pacer hands it a time base.

* :class:`SimTime` (lockstep, and the offline runner): simulated time. ``now`` is the time of
  the period the node is working on, set by its pacer; a sample takes effect from the first
  period at or after ``max(its stamp, now)`` - a demand published ahead of time is in force
  from its stamp, one that arrives late (its writer was stopped) from when it arrived; stamps
  must lie on the period grid; the law's time of sample k is ``k * period`` exactly (the
  float the offline runner passes).
* :class:`RunTime` (realtime): the loop's :class:`~ewb_runtime.run_clock.RunClock` (monotonic
  time without the process' own stalls). A sample takes effect when it arrives; stamps (the
  writer's wall clock) must lie in a window around this host's wall clock.

Both make the same gates (:class:`~ewb_runtime.guards.StampGate`) for a periodic stream (the
encoder) and an aperiodic one (a demand), so a node builds them without a branch.
"""

from __future__ import annotations

import time
from typing import Callable, Protocol

from ewb_runtime.guards import StampGate

__all__ = ['TimeBase', 'SimTime', 'RunTime', 'ClockFollower', 'STAMP_TOLERANCE_S',
           'STAMP_WINDOW_S']

#: Defaults of the realtime stamp window: how far a stamp may lead this host's clock (clock
#: offset between hosts), and how old it may be.
STAMP_TOLERANCE_S = 0.005
STAMP_WINDOW_S = 1.0
#: Lockstep: a periodic stream may skip this many periods between two valid samples (a lost
#: or refused sample is no reason to refuse the next one); an aperiodic stream may lead the
#: node's time by this much (a demand player runs ahead of /clock).
_MAX_GAP_PERIODS = 100
_SIM_LEAD_NS = 1_000_000_000


class TimeBase(Protocol):
    def now(self) -> float:
        """The supervision time now, s."""
        ...

    def effective(self, stamp_ns: int) -> float:
        """When a sample stamped ``stamp_ns`` that arrives now takes effect, s."""
        ...

    def law_time(self, stamp_ns: int) -> float:
        """The time the law is stepped at for the sample stamped ``stamp_ns``, s."""
        ...

    def periodic_gate(self, what: str, period_ns: int) -> StampGate:
        ...

    def aperiodic_gate(self, what: str) -> StampGate:
        ...

    def reference_ns(self) -> int | None:
        """What stamp windows are judged against (None: no window)."""
        ...


class SimTime:
    """Simulated time (see the module docstring)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = float(period_s)
        self.period_ns = int(round(self.period_s * 1e9))
        self._now = 0.0

    def advance(self, now_s: float) -> None:
        """The period the node now works on (never goes back)."""
        self._now = max(self._now, now_s)

    def now(self) -> float:
        return self._now

    def effective(self, stamp_ns: int) -> float:
        # The first period at or after the stamp, as the very float that period's time is
        # (k * period): a stamp's own ns * 1e-9 can be an ulp above it and miss the period.
        return max(-(-stamp_ns // self.period_ns) * self.period_s, self._now)

    def law_time(self, stamp_ns: int) -> float:
        return (stamp_ns // self.period_ns) * self.period_s

    def grid_time(self, stamp_ns: int) -> float:
        """The period's time of an on-grid stamp, the float ``k * period``."""
        return self.law_time(stamp_ns)

    def periodic_gate(self, what: str, period_ns: int) -> StampGate:
        return StampGate(what, period_ns, _MAX_GAP_PERIODS * period_ns, on_grid=True)

    def aperiodic_gate(self, what: str) -> StampGate:
        return StampGate(what, 0, 10**18, strictly_increasing=False, max_lead_ns=_SIM_LEAD_NS)

    def reference_ns(self) -> int | None:
        return int(round(self._now * 1e9))


class RunTime:
    """The realtime loop's clock (see the module docstring)."""

    def __init__(self, clock: Callable[[], float], tolerance_s: float = STAMP_TOLERANCE_S,
                 window_s: float = STAMP_WINDOW_S,
                 wall_ns: Callable[[], int] = time.time_ns) -> None:
        self._clock = clock
        self._wall_ns = wall_ns
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.window_ns = int(window_s * 1e9)
        self._first_ns: int | None = None

    def now(self) -> float:
        return self._clock()

    def effective(self, stamp_ns: int) -> float:
        return self._clock()

    def law_time(self, stamp_ns: int) -> float:
        # The writer's stamps are its wall clock: the law counts from the first one.
        if self._first_ns is None:
            self._first_ns = stamp_ns
        return (stamp_ns - self._first_ns) * 1e-9

    def periodic_gate(self, what: str, period_ns: int) -> StampGate:
        return StampGate(what, period_ns, 10**18, max_age_ns=self.window_ns,
                         max_lead_ns=self.tolerance_ns)

    def aperiodic_gate(self, what: str) -> StampGate:
        return StampGate(what, 0, 10**18, strictly_increasing=False,
                         max_lead_ns=self.tolerance_ns, max_age_ns=self.window_ns)

    def reference_ns(self) -> int | None:
        return self._wall_ns()


class ClockFollower:
    """Which periods a player publishes as ``/clock`` moves (plain Python): every period up to
    ``clock + lookahead``, once each; a jump ahead of more than ``catch_up`` skips the gap, a
    jump back plays on from the new time. The lockstep pacer and the offline runner both ask
    it, so a player's samples go out at the same simulated moments in both."""

    def __init__(self, period_ns: int, lookahead_ns: int, catch_up_ns: int) -> None:
        self.period_ns = int(period_ns)
        self.lookahead_ns = int(lookahead_ns)
        self.catch_up_ns = int(catch_up_ns)
        self.next_j = 0                  # the next period to publish
        self.seen_ns = -1
        self.jumps = 0
        self.skipped = 0

    def advance(self, clock_ns: int) -> tuple[list[int], str | None, int]:
        """``(periods to publish, in ns; 'ahead', 'back' or None; periods skipped)``."""
        period = self.period_ns
        jump, skipped = None, 0
        if clock_ns < self.seen_ns:
            jump = 'back'
            self.next_j = -(-clock_ns // period)
        elif clock_ns - self.next_j * period > self.catch_up_ns:
            jump, skipped = 'ahead', clock_ns // period - self.next_j
            self.next_j = clock_ns // period
            self.skipped += skipped
        if jump:
            self.jumps += 1
        self.seen_ns = clock_ns
        out = []
        while self.next_j * period <= clock_ns + self.lookahead_ns:
            out.append(self.next_j * period)
            self.next_j += 1
        return out, jump, skipped
