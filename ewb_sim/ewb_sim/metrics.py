"""Closed-loop metrics shared by ``ewb-sim run``, ``ewb-bringup`` and ``ewb-bag metrics``."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

__all__ = ['Trace', 'TRACE_COLUMNS', 'compute_metrics', 'METRIC_KEYS', 'SETTLING_BAND',
           'MU_RMS_FROM_S', 'tracking_figures', 'TRACKING_KEYS']

#: Columns of trace.csv, in order.
TRACE_COLUMNS = ('t', 'demand_N', 'clamp_force_N', 'voltage_V', 'motor_angle_rad',
                 'motor_rate_rad_s', 'current_A', 'mu_true', 'mu_hat')
#: Tracking figures of :func:`tracking_figures`, over the second half of the run (the last
#: three ``None`` unless the demand is periodic there).
TRACKING_KEYS = ('tracking_rms_error_N', 'tracking_peak_error_N', 'mu_max_abs_error',
                 'demand_frequency_hz', 'amplitude_ratio', 'phase_lag_deg')
METRIC_KEYS = ('settling_time_s', 'overshoot_pct', 'steady_state_error_N', 'max_abs_voltage_V',
               'input_energy_J', 'mu_true_final', 'mu_hat_final', 'mu_error_final',
               'mu_rms_error', 'diverged', 'settling_bound_s', 'settling_to_bound',
               *TRACKING_KEYS)
SETTLING_BAND = 0.02     #: +-2 % of the final demand (docs/design.md section 4)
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
    #: The law's encoder-only clamp-force estimate F_N-hat at ``t[k]`` (eq 35 with K_D-hat), N,
    #: when the trace's source kept it (an optional last column of trace.csv).
    clamp_force_hat_N: np.ndarray | None = None

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]] | np.ndarray, energy: Sequence[float],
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


def _periodic_lag(d: np.ndarray) -> float | None:
    """The period of ``d`` in samples (sub-sample), or None if it does not repeat.

    The first autocorrelation peak within 5 % of the highest (a sine has equal peaks at every
    multiple of its period) is the candidate; the lag where the signal shifted against itself
    differs least, searched within 10 % of it and refined by a parabola, is the period, accepted
    only if the shifted signal matches itself to 1 % of its range (plus the largest change
    between two samples, what interpolating across a steep ramp may miss).
    """
    n = len(d)
    span = float(np.ptp(d))
    if n < 8 or not span > 1e-9 * max(1.0, float(np.max(np.abs(d)))):
        return None
    x = d - d.mean()
    spectrum = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n] / np.arange(n, 0, -1)
    acf /= acf[0]
    below = np.flatnonzero(acf[:n // 2 + 1] < 0.0)
    if not len(below):
        return None
    # Past the main lobe (the first zero crossing); at least two periods are compared.
    lags = np.arange(max(2, int(below[0])), n // 2 + 1)
    peaks = [k for k in lags if acf[k] >= acf[k - 1] and acf[k] >= acf[k + 1] and acf[k] > 0.5]
    if not peaks:
        return None
    best = max(acf[k] for k in peaks)
    k = next(k for k in peaks if acf[k] >= best - 0.05)

    def mismatch(m: int) -> float:
        return float(np.mean((d[m:] - d[:-m]) ** 2))
    # The autocorrelation's peak is biased by a window of a non-whole number of periods.
    near = range(max(2, int(0.9 * k)), min(n // 2, int(1.1 * k) + 1) + 1)
    m = min(near, key=mismatch)
    lag = float(m)
    if near.start < m < near.stop - 1:
        y0, y1, y2 = mismatch(m - 1), mismatch(m), mismatch(m + 1)
        curvature = y0 - 2 * y1 + y2
        if curvature > 0:
            lag += 0.5 * (y0 - y2) / curvature
    i = np.arange(n)
    shifted = np.interp(i[i >= lag] - lag, i, d)
    # Linear interpolation across a steep sample-to-sample change errs by up to that change.
    if np.max(np.abs(d[i >= lag] - shifted)) > 0.01 * span + np.max(np.abs(np.diff(d))):
        return None
    return float(lag)


def tracking_figures(t: np.ndarray, demand: np.ndarray, force: np.ndarray,
                     mu_hat: np.ndarray | None = None,
                     mu_true: np.ndarray | None = None) -> dict[str, Any]:
    """Tracking of the demand over the second half of the run (the first is the start-up).

    ``tracking_rms_error_N`` / ``tracking_peak_error_N``: RMS and largest |F_N - demand|;
    ``mu_max_abs_error``: largest |mu-hat - mu_p|. For a demand that repeats there (sine, ABS
    pattern, a periodic table): its fundamental ``demand_frequency_hz`` (from the
    autocorrelation), and over the whole periods at the end of the run the fundamentals of
    demand and clamp force by least squares: ``amplitude_ratio`` |F_N|/|demand| and
    ``phase_lag_deg`` (positive: the force lags), in (-180, 180].
    """
    n = len(t)
    half = slice(n // 2, n)
    out: dict[str, Any] = dict.fromkeys(TRACKING_KEYS)
    err = force[half] - demand[half]
    if not len(err) or not np.all(np.isfinite(err)):
        return out
    out['tracking_rms_error_N'] = float(np.sqrt(np.mean(err ** 2)))
    out['tracking_peak_error_N'] = float(np.max(np.abs(err)))
    if mu_hat is not None and mu_true is not None:
        out['mu_max_abs_error'] = _finite_or_none(
            float(np.max(np.abs(mu_hat[half] - mu_true[half]))))
    d, tt = demand[half], t[half]
    lag = _periodic_lag(d) if len(tt) > 1 else None
    if lag is None:
        return out
    dt = float(np.median(np.diff(tt)))
    period = lag * dt
    cycles = int((tt[-1] + dt - tt[0]) / period + 1e-9)
    whole = tt > tt[-1] + dt - cycles * period - 0.5 * dt
    w = 2 * math.pi / period
    basis = np.column_stack([np.ones(whole.sum()), np.cos(w * tt[whole]), np.sin(w * tt[whole])])
    (_, dc, ds), (_, fc, fs) = (np.linalg.lstsq(basis, y[half][whole], rcond=None)[0]
                                for y in (demand, force))
    # a cos + b sin = |.| sin(w t + atan2(a, b)): the phase of each fundamental.
    lag_rad = math.atan2(dc, ds) - math.atan2(fc, fs)
    lag_deg = math.degrees(math.atan2(math.sin(lag_rad), math.cos(lag_rad)))
    out['demand_frequency_hz'] = 1.0 / period
    out['amplitude_ratio'] = math.hypot(fc, fs) / math.hypot(dc, ds)
    out['phase_lag_deg'] = 180.0 if lag_deg == -180.0 else lag_deg
    return out


def compute_metrics(trace: Trace, settling_bound_s: float | None = None) -> dict[str, Any]:
    """The metrics of docs/design.md section 4: the keys of ``metrics.json`` (SI units).

    ``settling_time_s`` is the last time the clamp force is outside +-2 % of the final demand
    (0 if never outside, ``None`` if still outside at the end). ``overshoot_pct`` is the peak
    above the final demand in percent of it (>= 0). ``input_energy_J`` is ``int u i dt``.
    ``settling_bound_s`` is the 12 V time-optimal settling for the run's step when the caller
    knows it (:mod:`ewb_sim.bound`; ``ewb-sim run`` does), and ``settling_to_bound`` the ratio;
    ``None`` otherwise. The tracking figures are :func:`tracking_figures`'.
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
        'settling_bound_s': settling_bound_s,
        'settling_to_bound': (settling / settling_bound_s
                              if settling is not None and settling_bound_s else None),
        **tracking_figures(t, demand, force, trace.mu_hat, trace.mu_true),
    }
