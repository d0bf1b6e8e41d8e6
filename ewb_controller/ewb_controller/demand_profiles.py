"""Clamp-force demand profiles: one grammar for ``ewb-sim run --demand``, ``ewb-bringup --demand``
and the demand player's ``profile`` parameter (plain Python, no ROS).

Specs (forces in N, times in s, frequencies in Hz):

* ``step:F[,T_S]`` - F from T_S on (default 0), 0 before;
* ``modified:F[,RISE_S]`` - the quintic of section 6.3 from 0 to F over RISE_S (default 0.2);
* ``sine:MEAN,AMP,HZ`` - ``MEAN + AMP sin(2 pi HZ t)``;
* ``abs:PEAK,DEPTH,HZ[,START_S]`` - an ABS-like modulation: PEAK as a step at t = 0, held until
  START_S (default 0.2), then cycles at HZ, each one release / hold low / apply / hold peak
  (:data:`ABS_PHASES`), down to ``PEAK (1 - DEPTH)`` and back;
* ``csv:PATH`` - columns ``t,clamp_force_N``, linearly interpolated, held at the ends.

Every profile is a function of the sample time only, continuous wherever the spec does not ask
for a step, so that the demand player (evaluating at ``j * period`` in integer nanoseconds) and
the offline runner (at ``k * dt``) agree to rounding.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ewb_controller.reference import ModifiedReference
from ewb_plant.time_table import read_time_table

__all__ = ['parse_demand_profile', 'step_spec', 'ABS_PHASES', 'ABS_DEFAULT_START_S',
           'PROFILE_GRAMMAR']

#: One line naming every form, for help texts and refusals.
PROFILE_GRAMMAR = ('step:F[,T_S] | modified:F[,RISE_S] | sine:MEAN,AMP,HZ | '
                   'abs:PEAK,DEPTH,HZ[,START_S] | csv:PATH')

#: Shares of one ABS cycle: pressure dump (fast linear release), hold low, re-apply (linear
#: build-up), hold at the peak. ABS valves dump fast and build up slowly; the shares are the
#: usual proportions of a wheel-slip cycle, not a particular controller's.
ABS_PHASES = (('release', 0.1), ('hold_low', 0.3), ('apply', 0.4), ('hold_peak', 0.2))
#: Default START_S of ``abs:``: the initial application settles (and the mu estimate with it)
#: before the modulation begins.
ABS_DEFAULT_START_S = 0.2


def step_spec(force_N: float) -> str:
    """The profile spec of a constant demand applied at t = 0 (what ``--force F`` means)."""
    return f'step:{float(force_N)!r}'


def _finite(values: list[float], spec: str) -> list[float]:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'demand profile {spec!r}: values must be finite')
    return values


def _no_pull(lowest: float, spec: str) -> None:
    # A clamp force is a push: a negative demand is no brake command at all.
    if lowest < 0:
        raise ValueError(f'demand profile {spec!r}: goes down to {lowest:g} N; a clamp-force '
                         'demand must be >= 0')


def _abs_profile(values: list[float], spec: str) -> Callable[[float], float]:
    peak, depth, hz = values[:3]
    start = values[3] if len(values) == 4 else ABS_DEFAULT_START_S
    for name, value, ok, rule in (('PEAK', peak, peak > 0, '> 0'),
                                  ('DEPTH', depth, 0 < depth <= 1, 'in (0, 1]'),
                                  ('HZ', hz, hz > 0, '> 0'),
                                  ('START_S', start, start >= 0, '>= 0')):
        if not ok:
            raise ValueError(f'demand profile {spec!r}: {name}={value:g} must be {rule}')
    low = peak * (1.0 - depth)
    period = 1.0 / hz
    t_release, t_low, t_apply, _ = (share * period for _, share in ABS_PHASES)

    def demand(t_s: float) -> float:
        if t_s < start:
            return peak if t_s >= 0 else 0.0
        tau = math.fmod(t_s - start, period)
        if tau < t_release:
            return peak - (peak - low) * tau / t_release
        tau -= t_release
        if tau < t_low:
            return low
        tau -= t_low
        if tau < t_apply:
            return low + (peak - low) * tau / t_apply
        return peak
    return demand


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
    if kind == 'abs' and len(values) in (3, 4):
        return _abs_profile(values, spec)
    raise ValueError(f'demand profile {spec!r}: expected step:F[,T_S], modified:F[,RISE_S], '
                     'sine:MEAN,AMP,HZ, abs:PEAK,DEPTH,HZ[,START_S] or csv:PATH')
