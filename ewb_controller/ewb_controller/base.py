"""The interface every control law shares: ``update(t, measurement, demand) -> ControlOutput``.

Laws are stepped, never self-timed (the ros2_control ``update(time, period)`` convention): the
caller passes the time of each sample; the period is the configured one (the control rate),
never derived from a time stamp - a missed sample counts as whole periods, at most
:data:`MAX_SKIPPED_PERIODS`.

One law, N scenarios
--------------------
A law may be *array-native* (class attribute ``array_native = True``): built from a sequence of
N :class:`~ewb_plant.params.EWBParams` it steps N scenarios at once, with every field of the
:class:`Measurement` and the demand an ndarray of shape (N,) (numpy broadcasting; a float that
is the same for all scenarios broadcasts) and every field of its :class:`ControlOutput` one too.
The time ``t_s`` is one float for all of them. Built from one ``EWBParams`` and called with
floats, the same law returns floats. The suite's laws are written once for both, on the
operations of :class:`ScalarOps` (Python floats: a single run costs what scalar code costs) or
:class:`ArrayOps` (numpy), chosen by :func:`ops_for`: masks instead of branches, so that a
scenario's numbers are the same whichever way it is run.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import TYPE_CHECKING, Any, Callable, Generic, Protocol, Sequence

import numpy as np
import numpy.typing as npt

from ewb_plant.params import EWBParams

if TYPE_CHECKING:
    # PEP 696 defaults, for the type checker only (Python 3.11's TypeVar has none): a bare
    # ``Measurement`` or ``ControlOutput`` is the scalar one.
    from typing_extensions import TypeVar
    V = TypeVar('V', covariant=True, default=float)
    B = TypeVar('B', covariant=True, default=bool)
else:
    V = typing.TypeVar('V', covariant=True)
    B = typing.TypeVar('B', covariant=True)

__all__ = ['Measurement', 'ControlOutput', 'Controller', 'ArrayController', 'NEEDS_ENCODER',
           'NEEDS_CLAMP_FORCE', 'NEEDS_FULL_STATE', 'NEEDS', 'saturate', 'elapsed_periods',
           'MAX_SKIPPED_PERIODS', 'supply_limit', 'FloatArray', 'BoolArray', 'ScalarOps',
           'ArrayOps', 'Ops', 'ops_for', 'per_scenario', 'scenario_count', 'is_array_native']

#: What a float field holds for N scenarios.
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

NEEDS_ENCODER = 'encoder'
NEEDS_CLAMP_FORCE = 'clamp_force'
NEEDS_FULL_STATE = 'full_state'
#: Every input a law may declare in ``needs``.
NEEDS = frozenset({NEEDS_ENCODER, NEEDS_CLAMP_FORCE, NEEDS_FULL_STATE})

#: A gap between two samples counts as at most this many periods (no integration over a stall).
MAX_SKIPPED_PERIODS = 100


@dataclasses.dataclass(frozen=True)
class Measurement(Generic[V]):
    """What a law may read. The paper's encoder-only laws use the first two fields only.

    Floats for one run; for N scenarios of an array-native law, ndarrays of shape (N,) (a float
    field broadcasts) and ``full_state`` of shape (5, N).
    """

    motor_angle_rad: V
    motor_rate_rad_s: V
    clamp_force_N: V | float = math.nan        #: force sensor (PI baseline only)
    full_state: np.ndarray | None = None       #: [x_w, v_w, theta, omega, i] (full-model SMC)
    supply_voltage_V: V | float = math.nan     #: measured supply; NaN: the configured U_max


@dataclasses.dataclass(frozen=True)
class ControlOutput(Generic[V, B]):
    """A law's answer: floats for one run, ndarrays of shape (N,) for N scenarios."""

    voltage_V: V                     #: command after saturation at +-U_max
    saturated: B                     #: the law asked for more than the supply gives
    pad_mu_hat: V                    #: mu estimate (the design mu_c for non-adaptive laws)
    q_hat: V                         #: adapted q-hat of eq 45, 1/s^2 (NaN if the law has none)
    clamp_force_hat_N: V             #: encoder-only clamp-force estimate (eq 35 with K_D-hat)
    brake_force_hat_N: V             #: mu-hat * F_N-hat
    sliding_variable: V              #: s of eq 42/68 (or 16 for the full model), NaN if none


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


class ArrayController(Protocol):
    """An array-native law built for N scenarios (``array_native = True``, module docstring)."""

    name: str
    needs: frozenset[str]

    def reset(self) -> None: ...

    def update(self, t_s: float, measurement: Measurement[FloatArray],
               demand_N: FloatArray) -> ControlOutput[FloatArray, BoolArray]: ...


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


# -- one law for one run and for N scenarios --------------------------------------------------
class ScalarOps:
    """The operations a law is written on, for Python floats (one run).

    Each has the meaning of its :class:`ArrayOps` namesake; ``where`` takes both values already
    computed (as a mask does), so a law must keep both sides finite and defined - replace the
    operand of a division or a logarithm where it is not used, never branch around it.
    """

    inf = math.inf

    @staticmethod
    def where(mask: Any, a: Any, b: Any) -> Any:
        return a if mask else b

    @staticmethod
    def clip(value: Any, low: Any, high: Any) -> Any:
        """``min(max(value, low), high)`` (NaN stays NaN)."""
        return min(max(value, low), high)

    minimum = staticmethod(min)
    maximum = staticmethod(max)
    sqrt = staticmethod(math.sqrt)
    log1p = staticmethod(math.log1p)
    isfinite = staticmethod(math.isfinite)
    copysign = staticmethod(math.copysign)

    @staticmethod
    def logical_not(mask: Any) -> Any:
        return not mask

    @staticmethod
    def keep(value: Any) -> Any:
        """A value a law holds past the call that gave it (a float cannot change)."""
        return value

    @staticmethod
    def any(mask: Any) -> bool:
        return bool(mask)

    @staticmethod
    def all(mask: Any) -> bool:
        return bool(mask)


class ArrayOps:
    """The operations of :class:`ScalarOps` on ndarrays of shape (N,) (N scenarios)."""

    inf = math.inf

    @staticmethod
    def where(mask: Any, a: Any, b: Any) -> Any:
        return np.where(mask, a, b)

    @staticmethod
    def clip(value: Any, low: Any, high: Any) -> Any:
        """``minimum(maximum(value, low), high)``, the order of :meth:`ScalarOps.clip`."""
        return np.minimum(np.maximum(value, low), high)

    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    sqrt = staticmethod(np.sqrt)
    log1p = staticmethod(np.log1p)
    isfinite = staticmethod(np.isfinite)
    copysign = staticmethod(np.copysign)
    logical_not = staticmethod(np.logical_not)

    @staticmethod
    def keep(value: Any) -> Any:
        """A copy: the caller may refill its measurement arrays in place after the call."""
        return np.array(value, dtype=float)

    # The method of the array, where it is one: np.any's dispatch costs as much as the test.
    @staticmethod
    def any(mask: Any) -> bool:
        return bool(mask.any()) if isinstance(mask, np.ndarray) else bool(mask)

    @staticmethod
    def all(mask: Any) -> bool:
        return bool(mask.all()) if isinstance(mask, np.ndarray) else bool(mask)


Ops = type[ScalarOps] | type[ArrayOps]


def scenario_count(params: EWBParams | Sequence[EWBParams]) -> int | None:
    """None for one ``EWBParams`` (floats), N for a sequence of N (arrays of shape (N,))."""
    if isinstance(params, EWBParams):
        return None
    if not params or not all(isinstance(p, EWBParams) for p in params):
        raise TypeError('params: expected EWBParams or a non-empty sequence of EWBParams')
    return len(params)


def ops_for(params: EWBParams | Sequence[EWBParams]) -> Ops:
    """:class:`ScalarOps` for one ``EWBParams``, :class:`ArrayOps` for a sequence."""
    return ScalarOps if scenario_count(params) is None else ArrayOps


def per_scenario(params: EWBParams | Sequence[EWBParams],
                 design: Callable[[EWBParams], tuple[float, ...]]) -> tuple[Any, ...]:
    """Design values per scenario: ``design(params)`` for one ``EWBParams``, and for a sequence
    each value as an ndarray of shape (N,) (``design`` called once per distinct parameter set,
    so a sweep of 1,000 scenarios over three designs computes three)."""
    if scenario_count(params) is None:
        assert isinstance(params, EWBParams)
        return design(params)
    assert not isinstance(params, EWBParams)
    seen: dict[EWBParams, tuple[float, ...]] = {}
    rows = []
    for p in params:
        row = seen.get(p)
        if row is None:
            row = seen[p] = tuple(float(v) for v in design(p))
        rows.append(row)
    return tuple(np.array(col, dtype=float) for col in zip(*rows))


def is_array_native(law: Any) -> bool:
    """Whether a law (class or instance) declares ``array_native = True``."""
    return getattr(law, 'array_native', False) is True
