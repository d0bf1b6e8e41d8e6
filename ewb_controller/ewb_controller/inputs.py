"""The controller's inputs besides the encoder, and demand supervision.

Plain Python (no ROS): the controller's core feeds them, tests drive them directly.

* :class:`StampedInput` - one such input: what is in force at a time, and (for a lockstep
  pacer) how far its stream has reached.
* :class:`DemandWatch` - what the controller does when the demand goes stale: a valid demand
  holds for ``demand_timeout_s``; after that the last valid demand is held ``demand_hold_s``
  longer, then ramped to ``demand_safe_N`` at ``demand_ramp_N_per_s``. Documented policy: a
  short gap (a lost sample, a short partition) is bridged without a change of clamp force; a
  long one ends in the safe demand (released by default), which the vehicle can compensate with
  the other corners; both are reported.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math

from ewb_plant.driver import TIME_RESOLUTION_S

__all__ = ['StampedInput', 'DemandWatch', 'DemandState', 'DemandPolicy']


class StampedInput:
    """One input besides the encoder (the demand; the PI baseline's force sensor; a measured
    supply): the valid samples, each with the time it takes effect, and how far the stream has
    reached.

    * :meth:`arrived` notes every sample of the bound writer whose stamp passed the stamp rules,
      valid value or not: a lockstep reader answers t_k once the stream has reached t_k (a
      refused value proves the writer spoke for that time as much as a good one);
    * :meth:`add` keeps a valid sample with its effective time (the node's time base decides:
      simulated time takes ``max(stamp, now)``, realtime the arrival); a sample whose stamp is
      not newer than the newest kept is a repeat and changes nothing - a writer stuck on its
      last sample does not keep its input fresh;
    * :meth:`in_force` is the newest sample in effect at ``now_s``; what is older can no longer
      be asked for and is dropped (bounded memory).
    """

    def __init__(self, name: str, maxlen: int = 20000) -> None:
        self.name = name
        self.reached_ns = -1
        self.maxlen = maxlen
        self._samples: collections.deque[tuple[float, int, float]] = collections.deque()
        self._newest_ns = -1
        self._in_force: tuple[float, int, float] | None = None

    def arrived(self, stamp_ns: int) -> None:
        self.reached_ns = max(self.reached_ns, stamp_ns)

    def add(self, stamp_ns: int, value: float, effective_s: float) -> None:
        if stamp_ns <= self._newest_ns:
            return
        self._newest_ns = stamp_ns
        self._samples.append((effective_s, stamp_ns, float(value)))
        while len(self._samples) > self.maxlen:
            self._samples.popleft()

    def in_force(self, now_s: float) -> tuple[float, float | None, int]:
        """(value, effective time, stamp) of the newest sample in effect at ``now_s``;
        ``(nan, None, -1)`` before the first."""
        samples = self._samples
        while samples and samples[0][0] <= now_s:
            self._in_force = samples.popleft()
        if self._in_force is None:
            return math.nan, None, -1
        eff, stamp, value = self._in_force
        return value, eff, stamp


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
        if age <= p.demand_timeout_s + TIME_RESOLUTION_S:
            return self.value_N, DemandState.FRESH
        held = age - p.demand_timeout_s - p.demand_hold_s
        if held <= TIME_RESOLUTION_S:
            return self.value_N, DemandState.HOLDING
        step = p.demand_ramp_N_per_s * held
        gap = p.demand_safe_N - self.value_N
        if abs(gap) <= step:
            return p.demand_safe_N, DemandState.SAFE
        return self.value_N + math.copysign(step, gap), DemandState.RAMPING
