"""Clamp-force reference shaping: step, and the modified reference of section 6.3 (Fig 13).

The modified reference moves to each new demand over ``rise_time_s`` along a quintic that starts
from the current shaped value, rate and acceleration and ends at rest on the demand. First and
second derivatives are continuous, which the feed-forward of eq 69 needs; the paper does not
give Fig 13's formula, only its properties (0.2 s, finite slew, smooth).

Array-native (:mod:`ewb_controller.base`): ``ModifiedReference(rise_time_s, size=N)`` shapes N
demands at once, each scenario with its own plan - it re-plans exactly those scenarios whose
demand changed, from their own motion; without ``size`` it takes and returns floats.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Generic

import numpy as np

from ewb_controller.base import ArrayOps, Ops, ScalarOps, V

#: Reference shapings: the demand itself, or the modified reference of section 6.3.
REFERENCES = ('step', 'modified')

__all__ = ['REFERENCES', 'ReferenceSample', 'StepReference', 'ModifiedReference',
           'make_reference']


@dataclasses.dataclass(frozen=True)
class ReferenceSample(Generic[V]):
    """The shaped reference: floats, or ndarrays of shape (N,) for N scenarios."""

    value: V           #: shaped clamp-force reference, N
    rate: V            #: its first derivative, N/s
    accel: V           #: its second derivative, N/s^2


class StepReference:
    """The demand itself; derivatives are zero (the step case of eq 43-44)."""

    name = 'step'

    def reset(self) -> None:
        pass

    def update(self, t_s: float, demand: Any) -> ReferenceSample[Any]:
        return ReferenceSample(demand, 0.0, 0.0)


class ModifiedReference:
    """Quintic transition to every new demand (section 6.3).

    Parameters
    ----------
    rise_time_s : float
        Duration of each transition, s.
    initial_value : float
        The shaped value before the first demand, N.
    size : int, optional
        N: shape N scenarios' demands at once (ndarrays of shape (N,)); None: floats.
    """

    name = 'modified'

    def __init__(self, rise_time_s: float = 0.2, initial_value: float = 0.0,
                 size: int | None = None) -> None:
        if not (math.isfinite(rise_time_s) and rise_time_s > 0.0):
            raise ValueError(f'rise_time_s={rise_time_s!r}: must be > 0')
        if size is not None and not (isinstance(size, int) and size >= 1):
            raise ValueError(f'size={size!r}: must be a whole number >= 1 (or None)')
        self.rise_time_s = float(rise_time_s)
        self.size = size
        self._ops: Ops = ScalarOps if size is None else ArrayOps
        self._initial_value = float(initial_value)
        self.reset()

    def _full(self, value: float) -> Any:
        return value if self.size is None else np.full(self.size, value)

    def reset(self) -> None:
        # NaN target: nothing planned yet (compares unequal to every demand).
        self._settled: tuple[float, ReferenceSample[Any]] | None = None
        self._target: Any = self._full(math.nan)
        self._t0: Any = self._full(0.0)
        zero = self._full(0.0)
        self._coeffs: tuple[Any, ...] = (self._full(self._initial_value),) + (zero,) * 5
        self._last: ReferenceSample[Any] = ReferenceSample(
            self._full(self._initial_value), zero, zero)

    def sample(self, t_s: float) -> ReferenceSample[Any]:
        """The planned reference at ``t_s``; the plan stays as it is (no new demand)."""
        if self._settled is not None and t_s >= self._settled[0]:
            # Every transition is over: the quintic at tau = T, as computed when it ended.
            return self._settled[1]
        m = self._ops
        T = self.rise_time_s
        elapsed = t_s - self._t0
        tau = m.clip(elapsed, 0.0, T)
        c0, c1, c2, c3, c4, c5 = self._coeffs
        value = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        rate = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
        accel = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
        done = elapsed >= T
        out = ReferenceSample(value, m.where(done, 0.0, rate), m.where(done, 0.0, accel))
        if m.all(done):
            self._settled = (t_s, out)
        return out

    def update(self, t_s: float, demand: Any) -> ReferenceSample[Any]:
        m = self._ops
        same = self._target == demand
        if not m.all(same):
            new = m.logical_not(same)
            # A scenario with a plan starts from where that plan is now, one without from rest
            # at the initial value.
            planned = m.logical_not(self._target != self._target)
            now = self.sample(t_s)
            last = self._last
            start = ReferenceSample(m.where(planned, now.value, last.value),
                                    m.where(planned, now.rate, last.rate),
                                    m.where(planned, now.accel, last.accel))
            plan = self._plan(start, demand)
            self._settled = None
            self._coeffs = tuple(m.where(new, c, old) for c, old in zip(plan, self._coeffs))
            self._t0 = m.where(new, t_s, self._t0)
            self._target = m.where(new, demand, self._target)
        self._last = self.sample(t_s)
        return self._last

    def _plan(self, start: ReferenceSample[Any], target: Any) -> tuple[Any, ...]:
        # Quintic with x(0), x'(0), x''(0) from the current motion and x(T) = target,
        # x'(T) = x''(T) = 0.
        T = self.rise_time_s
        x0, v0, a0 = start.value, start.rate, start.accel
        d = target - x0
        c3 = (20 * d - (12 * v0 + 3 * a0 * T) * T) / (2 * T ** 3)
        c4 = (-30 * d + (16 * v0 + 3 * a0 * T) * T) / (2 * T ** 4)
        c5 = (12 * d - (6 * v0 + a0 * T) * T) / (2 * T ** 5)
        return (x0, v0, a0 / 2, c3, c4, c5)


def make_reference(name: str, rise_time_s: float = 0.2, size: int | None = None
                   ) -> StepReference | ModifiedReference:
    """Reference shaping by name, for floats (``size`` None) or N scenarios."""
    if name == 'step':
        return StepReference()
    if name == 'modified':
        return ModifiedReference(rise_time_s, size=size)
    raise ValueError(f'reference={name!r}: expected one of {", ".join(REFERENCES)}')
