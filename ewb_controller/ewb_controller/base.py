"""The interface every control law shares: ``update(t, measurement, demand) -> ControlOutput``.

Laws are stepped, never self-timed (the ros2_control ``update(time, period)`` convention): the
caller passes the time of each sample and the law derives its period from it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np

__all__ = ['Measurement', 'ControlOutput', 'Controller', 'NEEDS_ENCODER', 'NEEDS_CLAMP_FORCE',
           'NEEDS_FULL_STATE']

NEEDS_ENCODER = 'encoder'
NEEDS_CLAMP_FORCE = 'clamp_force'
NEEDS_FULL_STATE = 'full_state'


@dataclasses.dataclass(frozen=True)
class Measurement:
    """What a law may read. The paper's encoder-only laws use the first two fields only."""

    motor_angle_rad: float
    motor_rate_rad_s: float
    clamp_force_N: float = math.nan            #: force sensor (PI baseline only)
    full_state: np.ndarray | None = None       #: [x_w, v_w, theta, omega, i] (full-model SMC)


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    voltage_V: float                 #: command after saturation at +-U_max
    voltage_unsaturated_V: float     #: what the law asked for
    saturated: bool
    pad_mu_hat: float                #: mu estimate (the design mu_c for non-adaptive laws)
    clamp_force_hat_N: float         #: encoder-only clamp-force estimate (eq 35 with K_D-hat)
    brake_force_hat_N: float         #: mu-hat * F_N-hat
    reference_N: float               #: shaped clamp-force reference
    motor_angle_ref_rad: float       #: theta_Md of eq 41
    sliding_variable: float          #: s of eq 42/68 (or 16 for the full model), NaN if none


class Controller(Protocol):
    name: str
    needs: frozenset[str]

    def reset(self) -> None: ...

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput: ...


def saturate(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)
