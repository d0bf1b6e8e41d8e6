"""Pad friction profiles mu_p(t) for the plant (paper section 6: constant, 0.5 Hz sine, ...).

Profiles are parsed from short specs used on the command line and as ROS parameters:
``0.35`` (constant), ``sine:MEAN,AMP,HZ``, ``step:BEFORE,AFTER,T_S``, ``csv:PATH`` (columns
``t,pad_mu``, linearly interpolated, held at the ends).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Protocol

import numpy as np

from ewb_plant.time_table import read_time_table

__all__ = ['FrictionProfile', 'ConstantMu', 'SineMu', 'StepMu', 'TableMu', 'parse_mu_profile']


class FrictionProfile(Protocol):
    def __call__(self, t_s: float) -> float: ...

    @property
    def spec(self) -> str: ...


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f'{name}={value!r}: must be finite')
    return float(value)


@dataclasses.dataclass(frozen=True)
class ConstantMu:
    value: float

    def __call__(self, t_s: float) -> float:
        return self.value

    @property
    def spec(self) -> str:
        return repr(self.value)


@dataclasses.dataclass(frozen=True)
class SineMu:
    """``mean + amplitude sin(2 pi f t)`` (Fig 9a; the paper does not print the amplitude)."""

    mean: float
    amplitude: float
    frequency_hz: float

    def __call__(self, t_s: float) -> float:
        return self.mean + self.amplitude * math.sin(2.0 * math.pi * self.frequency_hz * t_s)

    @property
    def spec(self) -> str:
        return f'sine:{self.mean!r},{self.amplitude!r},{self.frequency_hz!r}'


@dataclasses.dataclass(frozen=True)
class StepMu:
    before: float
    after: float
    t_change_s: float

    def __call__(self, t_s: float) -> float:
        return self.before if t_s < self.t_change_s else self.after

    @property
    def spec(self) -> str:
        return f'step:{self.before!r},{self.after!r},{self.t_change_s!r}'


@dataclasses.dataclass(frozen=True)
class TableMu:
    """Piecewise-linear profile from a table of (t, mu) samples."""

    t_s: tuple[float, ...]
    mu: tuple[float, ...]
    source: str = '<table>'

    def __call__(self, t_s: float) -> float:
        return float(np.interp(t_s, self.t_s, self.mu))

    @property
    def spec(self) -> str:
        return f'csv:{self.source}'


def _load_table(path: str) -> TableMu:
    t, mu = read_time_table(path, 'pad_mu')
    return TableMu(tuple(t), tuple(mu), str(Path(path)))


def parse_mu_profile(spec: str | float) -> FrictionProfile:
    """Parse a profile spec (see module docstring); raises ``ValueError`` naming the spec."""
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return ConstantMu(_finite('pad_mu', float(spec)))
    text = str(spec).strip()
    kind, _, rest = text.partition(':')
    try:
        if not rest:
            return ConstantMu(_finite('pad_mu', float(text)))
        if kind == 'csv':
            return _load_table(rest)
        values = [float(v) for v in rest.split(',')]
        if kind == 'sine' and len(values) == 3:
            mean, amp, hz = (_finite(n, v) for n, v in zip(('mean', 'amplitude', 'hz'), values))
            if hz < 0.0:
                raise ValueError('frequency must be >= 0')
            return SineMu(mean, amp, hz)
        if kind == 'step' and len(values) == 3:
            return StepMu(*(_finite(n, v) for n, v in zip(('before', 'after', 't'), values)))
    except ValueError as exc:
        raise ValueError(f'mu profile {text!r}: {exc}') from None
    raise ValueError(f'mu profile {text!r}: expected a number, sine:MEAN,AMP,HZ, '
                     'step:BEFORE,AFTER,T_S or csv:PATH')
