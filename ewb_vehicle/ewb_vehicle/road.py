"""The road under each wheel: a surface per side, changing at positions along the road.

Road positions are metres along the road from where the front axle stands at t = 0: a change
at X is reached by the front wheels after X m of travel and by the rear wheels a wheelbase
later.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

from ewb_vehicle.tyre import SURFACES

__all__ = ['Road', 'SIDES']

SIDES = ('left', 'right')


@dataclasses.dataclass(frozen=True)
class Road:
    """Per side, ``((x_0 = -inf, surface_0), (x_1, surface_1), ...)`` with x increasing.

    Build it with :meth:`uniform`, :meth:`split` and :meth:`with_change`.
    """

    left: tuple[tuple[float, str], ...]
    right: tuple[tuple[float, str], ...]

    def __post_init__(self) -> None:
        for side in SIDES:
            rows = getattr(self, side)
            if not rows or rows[0][0] != -math.inf:
                raise ValueError(f'{side}: the first segment must start at -inf')
            for x, surface in rows:
                if surface not in SURFACES:
                    raise ValueError(f'surface={surface!r}: expected one of '
                                     f'{", ".join(SURFACES)}')
                if x != -math.inf and not math.isfinite(x):
                    raise ValueError(f'surface change at x={x!r} m: must be finite')
            if any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
                raise ValueError(f'{side}: surface changes must lie at increasing positions')

    @classmethod
    def uniform(cls, surface: str) -> 'Road':
        return cls(((-math.inf, surface),), ((-math.inf, surface),))

    @classmethod
    def split(cls, left: str, right: str) -> 'Road':
        """Split-mu: one surface under the left wheels, another under the right."""
        return cls(((-math.inf, left),), ((-math.inf, right),))

    def with_change(self, x_m: float, surface: str, side: str | None = None) -> 'Road':
        """This road with ``surface`` from ``x_m`` on, on one side or (None) both."""
        if not math.isfinite(x_m):
            raise ValueError(f'surface change at x={x_m!r} m: must be finite')
        sides = SIDES if side is None else (side,)
        if any(s not in SIDES for s in sides):
            raise ValueError(f'side={side!r}: expected left or right')
        rows = {s: getattr(self, s) for s in SIDES}
        for s in sides:
            kept = tuple(r for r in rows[s] if r[0] != x_m)
            rows[s] = tuple(sorted(kept + ((x_m, surface),), key=lambda r: r[0]))
        return Road(rows['left'], rows['right'])

    def surface_at(self, side: str, x_m: float) -> str:
        rows: tuple[tuple[float, str], ...] = getattr(self, side)
        i = bisect.bisect_right([r[0] for r in rows], x_m) - 1
        return rows[max(i, 0)][1]

    def changes(self, side: str) -> tuple[float, ...]:
        """The positions where the surface on ``side`` changes."""
        return tuple(x for x, _ in getattr(self, side)[1:])

    @property
    def surfaces(self) -> tuple[str, ...]:
        """Every surface on the road, each once, in order of appearance."""
        seen: list[str] = []
        for side in SIDES:
            for _, s in getattr(self, side):
                if s not in seen:
                    seen.append(s)
        return tuple(seen)

    @property
    def is_uniform(self) -> bool:
        return len(self.surfaces) == 1

    def describe(self) -> str:
        if self.is_uniform:
            return self.surfaces[0]
        parts = []
        for side in SIDES:
            rows = getattr(self, side)
            text = rows[0][1] + ''.join(f' -> {s} at {x:g} m' for x, s in rows[1:])
            parts.append(f'{side}: {text}')
        return '; '.join(parts)
