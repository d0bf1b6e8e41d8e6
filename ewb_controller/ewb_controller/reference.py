"""Clamp-force reference shaping: step, and the modified reference of section 6.3 (Fig 13).

The modified reference moves to each new demand over ``rise_time_s`` along a quintic that starts
from the current shaped value, rate and acceleration and ends at rest on the demand. First and
second derivatives are continuous, which the feed-forward of eq 69 needs; the paper does not
give Fig 13's formula, only its properties (0.2 s, finite slew, smooth).
"""

from __future__ import annotations

import dataclasses
import math

#: Reference shapings: the demand itself, or the modified reference of section 6.3.
REFERENCES = ('step', 'modified')

__all__ = ['REFERENCES', 'ReferenceSample', 'StepReference', 'ModifiedReference',
           'make_reference']


@dataclasses.dataclass(frozen=True)
class ReferenceSample:
    value: float       #: shaped clamp-force reference, N
    rate: float        #: its first derivative, N/s
    accel: float       #: its second derivative, N/s^2


class StepReference:
    """The demand itself; derivatives are zero (the step case of eq 43-44)."""

    name = 'step'

    def reset(self) -> None:
        pass

    def update(self, t_s: float, demand: float) -> ReferenceSample:
        return ReferenceSample(demand, 0.0, 0.0)


class ModifiedReference:
    """Quintic transition to every new demand (section 6.3)."""

    name = 'modified'

    def __init__(self, rise_time_s: float = 0.2, initial_value: float = 0.0) -> None:
        if not (math.isfinite(rise_time_s) and rise_time_s > 0.0):
            raise ValueError(f'rise_time_s={rise_time_s!r}: must be > 0')
        self.rise_time_s = float(rise_time_s)
        self._initial_value = float(initial_value)
        self.reset()

    def reset(self) -> None:
        self._target: float | None = None
        self._t0 = 0.0
        self._coeffs = (self._initial_value, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._last = ReferenceSample(self._initial_value, 0.0, 0.0)

    def sample(self, t_s: float) -> ReferenceSample:
        """The planned reference at ``t_s``; the plan stays as it is (no new demand)."""
        T = self.rise_time_s
        tau = min(max(t_s - self._t0, 0.0), T)
        c0, c1, c2, c3, c4, c5 = self._coeffs
        value = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        rate = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
        accel = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
        if t_s - self._t0 >= T:
            return ReferenceSample(value, 0.0, 0.0)
        return ReferenceSample(value, rate, accel)

    def update(self, t_s: float, demand: float) -> ReferenceSample:
        if self._target is None or demand != self._target:
            start = self.sample(t_s) if self._target is not None else self._last
            self._plan(t_s, start, demand)
        self._last = self.sample(t_s)
        return self._last

    def _plan(self, t_s: float, start: ReferenceSample, target: float) -> None:
        # Quintic with x(0), x'(0), x''(0) from the current motion and x(T) = target,
        # x'(T) = x''(T) = 0.
        T = self.rise_time_s
        x0, v0, a0 = start.value, start.rate, start.accel
        d = target - x0
        c3 = (20 * d - (12 * v0 + 3 * a0 * T) * T) / (2 * T ** 3)
        c4 = (-30 * d + (16 * v0 + 3 * a0 * T) * T) / (2 * T ** 4)
        c5 = (12 * d - (6 * v0 + a0 * T) * T) / (2 * T ** 5)
        self._coeffs = (x0, v0, a0 / 2, c3, c4, c5)
        self._t0 = t_s
        self._target = target


def make_reference(name: str, rise_time_s: float = 0.2) -> StepReference | ModifiedReference:
    if name == 'step':
        return StepReference()
    if name == 'modified':
        return ModifiedReference(rise_time_s)
    raise ValueError(f'reference={name!r}: expected one of {", ".join(REFERENCES)}')
