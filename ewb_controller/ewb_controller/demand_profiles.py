"""Clamp-force demand profiles for the demand player (plain Python, no ROS).

Specs: ``step:F[,T_S]`` (F newtons from T_S, default 0), ``modified:F[,RISE_S]`` (the quintic of
section 6.3 from 0 to F over RISE_S, default 0.2), ``sine:MEAN,AMP,HZ``, ``csv:PATH`` (columns
``t,clamp_force_N``, linearly interpolated, held at the ends).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ewb_controller.reference import ModifiedReference
from ewb_plant.time_table import read_time_table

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
            t, f = read_time_table(rest, 'clamp_force_N')
        else:
            values = [float(v) for v in rest.split(',')]
    except (OSError, ValueError) as exc:
        raise ValueError(f'demand profile {spec!r}: {exc}') from None
    if kind == 'csv':
        _no_pull(float(f.min()), spec)
        return lambda ts: float(np.interp(ts, t, f))
    _finite(values, spec)
    if kind == 'step' and len(values) in (1, 2):
        force, t0 = values[0], (values[1] if len(values) == 2 else 0.0)
        _no_pull(force, spec)
        return lambda ts: force if ts >= t0 else 0.0
    if kind == 'modified' and len(values) in (1, 2):
        shaper = ModifiedReference(values[1] if len(values) == 2 else 0.2)
        force = values[0]
        _no_pull(force, spec)
        shaper.update(0.0, force)
        return lambda ts: shaper.sample(max(ts, 0.0)).value
    if kind == 'sine' and len(values) == 3:
        mean, amp, hz = values
        _no_pull(mean - abs(amp), spec)
        return lambda ts: mean + amp * math.sin(2 * math.pi * hz * ts)
    raise ValueError(f'demand profile {spec!r}: expected step:F[,T_S], modified:F[,RISE_S], '
                     'sine:MEAN,AMP,HZ or csv:PATH')
