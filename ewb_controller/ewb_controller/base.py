"""The interface every control law shares: ``update(t, measurement, demand) -> ControlOutput``.

Laws are stepped, never self-timed (the ros2_control ``update(time, period)`` convention): the
caller passes the time of each sample; the period is the configured one (the control rate),
never derived from a time stamp - a missed sample counts as whole periods, at most
:data:`MAX_SKIPPED_PERIODS`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np

__all__ = ['Measurement', 'ControlOutput', 'Controller', 'NEEDS_ENCODER', 'NEEDS_CLAMP_FORCE',
           'NEEDS_FULL_STATE', 'saturate', 'elapsed_periods', 'MAX_SKIPPED_PERIODS']

NEEDS_ENCODER = 'encoder'
NEEDS_CLAMP_FORCE = 'clamp_force'
NEEDS_FULL_STATE = 'full_state'

#: A gap between two samples counts as at most this many periods (no integration over a stall).
MAX_SKIPPED_PERIODS = 100


@dataclasses.dataclass(frozen=True)
class Measurement:
    """What a law may read. The paper's encoder-only laws use the first two fields only."""

    motor_angle_rad: float
    motor_rate_rad_s: float
    clamp_force_N: float = math.nan            #: force sensor (PI baseline only)
    full_state: np.ndarray | None = None       #: [x_w, v_w, theta, omega, i] (full-model SMC)
    supply_voltage_V: float = math.nan         #: measured supply; NaN: the configured U_max


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    voltage_V: float                 #: command after saturation at +-U_max
    saturated: bool                  #: the law asked for more than the supply gives
    pad_mu_hat: float                #: mu estimate (the design mu_c for non-adaptive laws)
    q_hat: float                     #: adapted q-hat of eq 45, 1/s^2 (NaN if the law has none)
    clamp_force_hat_N: float         #: encoder-only clamp-force estimate (eq 35 with K_D-hat)
    brake_force_hat_N: float         #: mu-hat * F_N-hat
    sliding_variable: float          #: s of eq 42/68 (or 16 for the full model), NaN if none


class Controller(Protocol):
    name: str
    needs: frozenset[str]
    config: Any

    def reset(self) -> None: ...

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput: ...

    def hold_voltage(self, measurement: Measurement) -> float:
        """The voltage that holds the present motor angle under the law's model (eq 39 at
        rest); freezes any adaptation (the data behind it is stale)."""
        ...

    def reconfigure(self, config: Any) -> 'Controller':
        """A law with new settings that carries on from this one (its state kept)."""
        ...


def saturate(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def elapsed_periods(t_s: float, t_prev_s: float, period_s: float) -> int:
    """Whole periods between two sample times, at least 1 and at most MAX_SKIPPED_PERIODS."""
    n = round((t_s - t_prev_s) / period_s)
    return min(max(int(n), 1), MAX_SKIPPED_PERIODS)


def supply_limit(measurement: Measurement, u_max: float) -> float:
    """The saturation level: the measured supply where there is one, else U_max."""
    v = measurement.supply_voltage_V
    return min(v, u_max) if math.isfinite(v) and v > 0.0 else u_max
