"""Clamp-force demand profiles for the demand player (plain Python, no ROS).

Specs: ``step:F[,T_S]`` (F newtons from T_S, default 0), ``modified:F[,RISE_S]`` (the quintic of
section 6.3 from 0 to F over RISE_S, default 0.2), ``sine:MEAN,AMP,HZ``, ``csv:PATH`` (columns
``t,clamp_force_N``, linearly interpolated, held at the ends).
"""

from __future__ import annotations

import csv
import math
from typing import Callable

import numpy as np

from ewb_controller.reference import ModifiedReference

__all__ = ['parse_demand_profile']


def _finite(values: list[float], spec: str) -> list[float]:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'demand profile {spec!r}: values must be finite')
    return values


def _no_pull(lowest: float, spec: str) -> None:
    # A clamp force is a push: a negative demand is no brake command at all.
    if lowest < 0:
        raise ValueError(f'demand profile {spec!r}: goes down to {lowest:g} N; a clamp-force '
                         'demand must be >= 0')


def parse_demand_profile(spec: str) -> Callable[[float], float]:
    """A function t_s -> demand in N; raises ValueError naming the spec."""
    kind, _, rest = spec.strip().partition(':')
    try:
        if kind == 'csv':
            with open(rest, newline='') as fh:
                rows = [(float(r['t']), float(r['clamp_force_N'])) for r in csv.DictReader(fh)]
            if not rows:
                raise ValueError('no rows')
            for line, (t_s, force) in enumerate(rows, start=2):
                if not (math.isfinite(t_s) and math.isfinite(force)):
                    raise ValueError(f'line {line}: t={t_s}, clamp_force_N={force}: '
                                     'values must be finite')
            t = np.array([r[0] for r in rows])
            f = np.array([r[1] for r in rows])
            if np.any(np.diff(t) <= 0):
                raise ValueError('t must be strictly increasing')
            _no_pull(float(f.min()), spec)
            return lambda ts: float(np.interp(ts, t, f))
        values = _finite([float(v) for v in rest.split(',')], spec)
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f'demand profile {spec!r}: {exc}') from None
    if kind == 'step' and len(values) in (1, 2):
        force, t0 = values[0], (values[1] if len(values) == 2 else 0.0)
        _no_pull(force, spec)
        return lambda ts: force if ts >= t0 else 0.0
    if kind == 'modified' and len(values) in (1, 2):
        shaper = ModifiedReference(values[1] if len(values) == 2 else 0.2)
        force = values[0]
        _no_pull(force, spec)
        shaper.update(0.0, force)
        return lambda ts: shaper._evaluate(max(ts, 0.0)).value
    if kind == 'sine' and len(values) == 3:
        mean, amp, hz = values
        _no_pull(mean - abs(amp), spec)
        return lambda ts: mean + amp * math.sin(2 * math.pi * hz * ts)
    raise ValueError(f'demand profile {spec!r}: expected step:F[,T_S], modified:F[,RISE_S], '
                     'sine:MEAN,AMP,HZ or csv:PATH')
