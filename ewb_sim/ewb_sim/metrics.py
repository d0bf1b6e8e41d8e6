"""Closed-loop metrics shared by ``ewb-sim run``, ``ewb-bringup`` and ``ewb-bag metrics``."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

__all__ = ['Trace', 'TRACE_COLUMNS', 'compute_metrics', 'METRIC_KEYS', 'SETTLING_BAND',
           'MU_RMS_FROM_S']

#: Columns of trace.csv, in order.
TRACE_COLUMNS = ('t', 'demand_N', 'clamp_force_N', 'voltage_V', 'motor_angle_rad',
                 'motor_rate_rad_s', 'current_A', 'mu_true', 'mu_hat')
METRIC_KEYS = ('settling_time_s', 'overshoot_pct', 'steady_state_error_N', 'max_abs_voltage_V',
               'input_energy_J', 'mu_true_final', 'mu_hat_final', 'mu_error_final',
               'mu_rms_error', 'diverged')
SETTLING_BAND = 0.02     #: +-2 % of the final demand (DESIGN.md section 4)
MU_RMS_FROM_S = 0.5      #: mu RMS error is taken after this time (skips the initial spike)
STEADY_WINDOW = 0.05     #: steady-state error: mean over the last 5 % of the run


@dataclasses.dataclass
class Trace:
    """Sampled closed loop. Row k holds the plant outputs at ``t[k]`` and the voltage applied
    over ``[t[k], t[k+1])``; ``energy_J[k]`` is ``int u i dt`` over that interval."""

    t: np.ndarray
    demand_N: np.ndarray
    clamp_force_N: np.ndarray
    voltage_V: np.ndarray
    motor_angle_rad: np.ndarray
    motor_rate_rad_s: np.ndarray
    current_A: np.ndarray
    mu_true: np.ndarray
    mu_hat: np.ndarray
    energy_J: np.ndarray
    diverged: bool = False
    sliding_variable: np.ndarray | None = None   #: s of the law, when it has one (Fig 2)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]], energy: Sequence[float],
                  diverged: bool = False, sliding_variable: Sequence[float] | None = None
                  ) -> 'Trace':
        a = np.asarray(rows, dtype=float).reshape(-1, len(TRACE_COLUMNS))
        cols = {name: a[:, i] for i, name in enumerate(TRACE_COLUMNS)}
        return cls(t=cols['t'], demand_N=cols['demand_N'], clamp_force_N=cols['clamp_force_N'],
                   voltage_V=cols['voltage_V'], motor_angle_rad=cols['motor_angle_rad'],
                   motor_rate_rad_s=cols['motor_rate_rad_s'], current_A=cols['current_A'],
                   mu_true=cols['mu_true'], mu_hat=cols['mu_hat'],
                   energy_J=np.asarray(energy, dtype=float), diverged=diverged,
                   sliding_variable=None if sliding_variable is None
                   else np.asarray(sliding_variable, dtype=float))

    def columns(self) -> np.ndarray:
        """The trace as an (n, 9) array in :data:`TRACE_COLUMNS` order."""
        return np.column_stack([getattr(self, n) for n in TRACE_COLUMNS])


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def compute_metrics(trace: Trace) -> dict[str, Any]:
    """Metrics of DESIGN.md section 4 and the issue's ``metrics.json`` (SI units).

    ``settling_time_s`` is the last time the clamp force is outside +-2 % of the final demand
    (0 if never outside, ``None`` if still outside at the end). ``overshoot_pct`` is the peak
    above the final demand in percent of it (>= 0). ``input_energy_J`` is ``int u i dt``.
    """
    t, force, demand = trace.t, trace.clamp_force_N, trace.demand_N
    n = len(t)
    if n == 0:
        raise ValueError('trace is empty')
    final_demand = float(demand[-1])
    band = SETTLING_BAND * abs(final_demand)
    outside = np.abs(force - final_demand) > band if final_demand != 0 else np.zeros(n, bool)
    if trace.diverged or not np.all(np.isfinite(force)):
        settling: float | None = None
    elif not outside.any():
        settling = 0.0
    elif outside[-1]:
        settling = None
    else:
        last = int(np.flatnonzero(outside)[-1])
        settling = float(t[last + 1])
    finite_force = force[np.isfinite(force)]
    peak = float(finite_force.max()) if finite_force.size else math.nan
    overshoot = (max(0.0, (peak - final_demand) / abs(final_demand) * 100.0)
                 if final_demand != 0 else 0.0)
    tail = slice(max(0, n - max(1, int(round(STEADY_WINDOW * n)))), n)
    sse = float(np.mean(force[tail] - demand[tail]))
    mu_err = trace.mu_hat - trace.mu_true
    late = t >= MU_RMS_FROM_S
    mu_rms = float(np.sqrt(np.mean(mu_err[late] ** 2))) if late.any() else math.nan
    return {
        'settling_time_s': settling,
        'overshoot_pct': _finite_or_none(overshoot),
        'steady_state_error_N': _finite_or_none(sse),
        'max_abs_voltage_V': _finite_or_none(float(np.max(np.abs(trace.voltage_V)))),
        'input_energy_J': _finite_or_none(float(np.sum(trace.energy_J))),
        'mu_true_final': _finite_or_none(float(trace.mu_true[-1])),
        'mu_hat_final': _finite_or_none(float(trace.mu_hat[-1])),
        'mu_error_final': _finite_or_none(float(mu_err[-1])),
        'mu_rms_error': _finite_or_none(mu_rms),
        'diverged': bool(trace.diverged),
    }
