"""The controller's inputs besides the encoder: alignment by stamp, and demand supervision.

Plain Python (no ROS): the controller node feeds them, tests drive them directly.

* :class:`InputAligner` - lockstep determinism. Each auxiliary input (the demand; the PI
  baseline's force sensor; a measured supply) is a series of ``(stamp, value)``; an encoder
  sample at ``t`` is answered once every series has reached ``t``, with the value in force at
  ``t`` (the newest sample stamped ``<= t``), exactly what the offline runner uses.
* :class:`DemandWatch` - what the controller does when the demand goes stale: a valid demand
  holds for ``demand_timeout_s``; after that the last valid demand is held ``demand_hold_s``
  longer, then ramped to ``demand_safe_N`` at ``demand_ramp_N_per_s``. Documented policy: a
  short gap (a lost sample, a short partition) is bridged without a change of clamp force; a
  long one ends in the safe demand (released by default), which the vehicle can compensate with
  the other corners; both are reported.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import enum
import math

__all__ = ['InputAligner', 'DemandWatch', 'DemandState', 'DemandPolicy']


class _Series:
    """(stamp ns, value) in stamp order, bounded: what can no longer be asked for is dropped."""

    def __init__(self, maxlen: int) -> None:
        self.stamps: collections.deque[int] = collections.deque()
        self.values: collections.deque[float] = collections.deque()
        self.maxlen = maxlen
        self.reached_ns = -1

    def add(self, t_ns: int, value: float) -> None:
        if self.stamps and t_ns < self.stamps[-1]:
            return                      # out of order: the validated stream never does this
        self.stamps.append(t_ns)
        self.values.append(value)
        self.reached_ns = max(self.reached_ns, t_ns)
        while len(self.stamps) > self.maxlen:
            self.stamps.popleft()
            self.values.popleft()

    def at(self, t_ns: int, default: float) -> float:
        i = bisect.bisect_right(self.stamps, t_ns) - 1
        if i < 0:
            return default
        value = self.values[i]
        for _ in range(i):               # older samples can no longer be asked for
            self.stamps.popleft()
            self.values.popleft()
        return value


class InputAligner:
    """Lockstep alignment of auxiliary inputs to encoder stamps (see the module docstring)."""

    def __init__(self, names: tuple[str, ...], maxlen: int = 20000) -> None:
        self._series = {n: _Series(maxlen) for n in names}
        self._last = {n: math.nan for n in names}

    def add(self, name: str, t_ns: int, value: float) -> None:
        """A valid sample of ``name`` (refused samples are never added: they prove nothing)."""
        self._series[name].add(t_ns, value)

    def ready(self, t_ns: int) -> bool:
        return all(s.reached_ns >= t_ns for s in self._series.values())

    def missing(self, t_ns: int) -> list[str]:
        return [n for n, s in self._series.items() if s.reached_ns < t_ns]

    def at(self, name: str, t_ns: int) -> float:
        """The value of ``name`` in force at ``t_ns`` (NaN before its first sample)."""
        self._last[name] = self._series[name].at(t_ns, self._last[name])
        return self._last[name]


class DemandState(enum.Enum):
    NONE = 'none'            #: no valid demand yet: 0 N
    FRESH = 'fresh'
    HOLDING = 'holding'      #: stale: the last valid demand held
    RAMPING = 'ramping'      #: stale: ramping to the safe demand
    SAFE = 'safe'            #: stale: at the safe demand


@dataclasses.dataclass(frozen=True)
class DemandPolicy:
    demand_timeout_s: float = dataclasses.field(default=0.1, metadata={
        'doc': 'A demand older than this is stale (ERROR while it lasts), s.',
        'range': (0.001, 3600.0)})
    demand_hold_s: float = dataclasses.field(default=0.5, metadata={
        'doc': 'Stale demand: hold the last valid one this much longer, s.',
        'range': (0.0, 3600.0)})
    demand_safe_N: float = dataclasses.field(default=0.0, metadata={
        'doc': 'Stale demand: then ramp to this clamp force, N.', 'range': (0.0, 1.0e6)})
    demand_ramp_N_per_s: float = dataclasses.field(default=20000.0, metadata={
        'doc': 'Stale demand: ramp rate towards the safe demand, N/s.', 'range': (1.0, 1.0e9)})

    def __post_init__(self) -> None:
        for name in ('demand_timeout_s', 'demand_hold_s', 'demand_safe_N',
                     'demand_ramp_N_per_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'{name}={v!r}: must be a finite number >= 0')
        if self.demand_timeout_s <= 0 or self.demand_ramp_N_per_s <= 0:
            raise ValueError('demand_timeout_s and demand_ramp_N_per_s must be > 0')


class DemandWatch:
    """The demand in force at ``now_s`` under :class:`DemandPolicy` (times in one time base)."""

    def __init__(self, policy: DemandPolicy) -> None:
        self.policy = policy
        self.value_N = 0.0
        self.last_valid_s: float | None = None

    def on_valid(self, value_N: float, now_s: float) -> None:
        self.value_N = float(value_N)
        self.last_valid_s = now_s

    def age_s(self, now_s: float) -> float:
        return math.inf if self.last_valid_s is None else now_s - self.last_valid_s

    def demand(self, now_s: float) -> tuple[float, DemandState]:
        p = self.policy
        if self.last_valid_s is None:
            return 0.0, DemandState.NONE
        age = now_s - self.last_valid_s
        if age <= p.demand_timeout_s:
            return self.value_N, DemandState.FRESH
        held = age - p.demand_timeout_s - p.demand_hold_s
        if held <= 0:
            return self.value_N, DemandState.HOLDING
        step = p.demand_ramp_N_per_s * held
        gap = p.demand_safe_N - self.value_N
        if abs(gap) <= step:
            return p.demand_safe_N, DemandState.SAFE
        return self.value_N + math.copysign(step, gap), DemandState.RAMPING
