"""Figures of a straight-line stop (docs/vehicle.md gives each definition and its source).

Distances and times count from the pedal's application (the first sample with a pedal
demand > 0), so that the brake's build-up is part of the stop. ``v0`` is the speed then.

* stopping distance and time; the *ideal*: the same car with every tyre held at the peak of
  the mu(s) under it (same load transfer and, where they are on, the same drag and rolling
  resistance), which no anti-lock law beats - on a uniform surface with the resistances off
  exactly ``v0^2 / (2 mu_peak g)``;
* MFDD (UN R13): ``(v_b^2 - v_e^2) / (25.92 (s_e - s_b))`` with v in km/h and s in m, between
  ``v_b = 0.8 v0`` and ``v_e = 0.1 v0``; ``mfdd_to_peak = MFDD / (mu_peak g)`` with mu_peak
  the surface's peak, on split-mu the mean of the two sides' (the ideal's), and none where
  the surface changes along the road;
* adhesion utilisation (UN R13-H): ``epsilon = z_AL / k_M`` with z_AL the braking rate with the
  anti-lock law cycling, here timed from 40 to 20 km/h (``z = 0.566 / t``), and k_M the
  adhesion the car could use at best, known exactly in simulation (mu_peak, effective);
* wheel lock: a wheel is *locked* while it does not turn - its circumferential speed below
  :data:`LOCK_SPEED_M_S` - and the vehicle moves faster than :data:`MOVING_SPEED_M_S`; the
  longest such stretch per wheel;
* slip RMS per wheel, largest clamp force per corner, the split-mu yaw-moment proxy
  ``M = (F_x,left - F_x,right) track / 2`` (peak |M| and its integral), and for runs in which
  every wheel locks the speed and the remaining distance from that moment.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ewb_vehicle.params import CORNERS, FRONT, GRAVITY_M_S2, LEFT, VehicleParams
from ewb_vehicle.road import Road
from ewb_vehicle.run import VehicleTrace
from ewb_vehicle.tyre import TyreCurve, tyre_curve

__all__ = ['stop_metrics', 'ideal_distance_m', 'mfdd_m_s2', 'locked', 'longest_lock_s',
           'LOCK_SPEED_M_S', 'MOVING_SPEED_M_S', 'KMH']

#: A wheel whose circumference moves slower than this (0.36 km/h: 0.3 rad/s at R = 0.31 m)
#: does not turn: it is locked.
LOCK_SPEED_M_S = 0.1
#: Locks count only while the vehicle moves faster than this, m/s.
MOVING_SPEED_M_S = 1.0
#: m/s per km/h.
KMH = 1.0 / 3.6


def _start(trace: VehicleTrace) -> int:
    applied = np.nonzero(trace.pedal_N > 0.0)[0]
    return int(applied[0]) if applied.size else 0


def _tyre_deceleration(params: VehicleParams, mu: list[float]) -> float:
    """a_x = sum mu_i F_z,i / m with the quasi-static load transfer (as the vehicle model)."""
    length, lf, h = params.wheelbase_m, params.cg_to_front_axle_m, params.cg_height_m
    front, rear = mu[0] + mu[1], mu[2] + mu[3]
    return GRAVITY_M_S2 * (front * (length - lf) + rear * lf) / (2.0 * length) \
        / (1.0 - h * (front - rear) / (2.0 * length))


def ideal_distance_m(params: VehicleParams, road: Road, speed_m_s: float, travel_m: float = 0.0,
                     tyre: str = 'burckhardt', speed_term_s_m: float = 0.0,
                     resistances: bool = True) -> float:
    """Distance to stop from ``speed_m_s`` at ``travel_m`` with every tyre at its peak.

    Integrates ``d(v^2)/dx = -2 a(v, x)`` piece by piece between the positions where a wheel
    meets a new surface; ``resistances`` False leaves drag and rolling resistance out even where
    the parameters have them on.
    """
    curves: dict[str, TyreCurve] = {s: tyre_curve(s, tyre, speed_term_s_m)
                                    for s in road.surfaces}
    offsets = [0.0 if FRONT[i] else -params.wheelbase_m for i in range(4)]
    sides = ['left' if LEFT[i] else 'right' for i in range(4)]
    # Travel at which some wheel meets a change: the pieces' ends.
    ends = sorted({x - offsets[i] for i in range(4) for x in road.changes(sides[i])
                   if x - offsets[i] > travel_m})
    drag = 0.5 * params.air_density_kg_m3 * params.drag_coefficient * params.frontal_area_m2 \
        / params.mass_kg if resistances and params.aero_drag else 0.0
    rolling = params.rolling_resistance_coefficient * GRAVITY_M_S2 \
        if resistances and params.rolling_resistance else 0.0
    x, energy = travel_m, speed_m_s ** 2
    for end in [*ends, math.inf]:
        here = [curves[road.surface_at(sides[i], x + offsets[i] + 1e-9)] for i in range(4)]
        if not speed_term_s_m and not drag:
            decel = _tyre_deceleration(params, [c.peak_mu() for c in here]) + rolling
            if energy <= 2.0 * decel * (end - x):
                return x + energy / (2.0 * decel) - travel_m
            energy -= 2.0 * decel * (end - x)
            x = end
            continue

        def slope(_: float, e: np.ndarray, here: list[TyreCurve] = here) -> list[float]:
            v = math.sqrt(max(float(e[0]), 0.0))
            a = _tyre_deceleration(params, [c.peak_mu(v) for c in here]) + rolling \
                + drag * v * v
            return [-2.0 * a]

        def stopped(_: float, e: np.ndarray) -> float:
            return float(e[0])
        stopped.terminal = True       # type: ignore[attr-defined]
        # The slowest the ideal car decelerates is at the highest speed (the speed term).
        slowest = _tyre_deceleration(params, [c.peak_mu(math.sqrt(energy)) for c in here]) \
            + rolling
        span_end = min(end, x + 1.01 * energy / (2.0 * slowest) + 1.0)
        sol = solve_ivp(slope, (x, span_end), [energy], events=stopped, rtol=1e-10,
                        atol=1e-10, max_step=max((span_end - x) / 50.0, 1e-3))
        if sol.t_events[0].size:
            return float(sol.t_events[0][0]) - travel_m
        energy, x = float(sol.y[0, -1]), end
    raise AssertionError('unreachable: the last piece ends at the stop')


def mfdd_m_s2(speed_m_s: np.ndarray, travel_m: np.ndarray, v0: float) -> float:
    """UN R13's mean fully developed deceleration between 0.8 v0 and 0.1 v0, m/s^2."""
    vb, ve = 0.8 * v0, 0.1 * v0
    if speed_m_s.min() > ve:
        return math.nan
    # The speed falls monotonically in a stop (to rounding); interpolate s at v.
    order = -speed_m_s
    sb = float(np.interp(-vb, order, travel_m))
    se = float(np.interp(-ve, order, travel_m))
    kmh_b, kmh_e = vb / KMH, ve / KMH
    return (kmh_b ** 2 - kmh_e ** 2) / (25.92 * (se - sb))


def locked(trace: VehicleTrace) -> np.ndarray:
    """(n, 4) booleans: each wheel locked at each sample (module docstring)."""
    v = trace.speed_m_s[:, None]
    return (trace.wheel_speed_rad_s * trace.params.wheel_radius_m < LOCK_SPEED_M_S) \
        & (v > MOVING_SPEED_M_S)


def longest_lock_s(trace: VehicleTrace) -> list[float]:
    """Per wheel, the longest run of locked samples, s."""
    out = []
    for column in locked(trace).T:
        best = run = 0
        for flag in column:
            run = run + 1 if flag else 0
            best = max(best, run)
        out.append(best * trace.period_s)
    return out


def _per_corner(values: Any) -> dict[str, float]:
    return {c: float(v) for c, v in zip(CORNERS, values)}


def _none_if_nan(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def stop_metrics(trace: VehicleTrace) -> dict[str, Any]:
    """Every figure of the module docstring, JSON-ready (None where it does not apply)."""
    p = trace.params
    k0 = _start(trace)
    v0 = float(trace.speed_m_s[k0])
    x0 = float(trace.travel_m[k0])
    g = GRAVITY_M_S2
    distance = float(trace.travel_m[-1]) - x0 if trace.stopped else math.nan
    duration = float(trace.t_s[-1] - trace.t_s[k0]) if trace.stopped else math.nan
    ideal = ideal_distance_m(p, trace.road, v0, x0, trace.tyre, trace.speed_term_s_m)
    # mu_peak: the surface's peak (its effective value where the road is not uniform).
    bare = ideal_distance_m(p, trace.road, v0, x0, trace.tyre, trace.speed_term_s_m,
                            resistances=False)
    mu_peak = v0 * v0 / (2.0 * g * bare)
    along = not (trace.road.changes('left') or trace.road.changes('right'))
    mfdd = mfdd_m_s2(trace.speed_m_s[k0:], trace.travel_m[k0:], v0)
    # z_AL from 40 to 20 km/h.
    speed, t = trace.speed_m_s[k0:], trace.t_s[k0:]
    z_al = math.nan
    if v0 > 40.0 * KMH and speed.min() < 20.0 * KMH:
        t40 = float(np.interp(-40.0 * KMH, -speed, t))
        t20 = float(np.interp(-20.0 * KMH, -speed, t))
        z_al = 20.0 * KMH / (g * (t20 - t40))
    lock = locked(trace)
    moving = (trace.speed_m_s > MOVING_SPEED_M_S) & (np.arange(len(trace)) >= k0)
    slip_rms = np.sqrt(np.mean(trace.slip[moving] ** 2, axis=0)) if moving.any() else \
        np.full(4, math.nan)
    left = trace.tyre_force_N[:, 0] + trace.tyre_force_N[:, 2]
    right = trace.tyre_force_N[:, 1] + trace.tyre_force_N[:, 3]
    yaw = (left - right) * 0.5 * p.track_width_m
    longest = longest_lock_s(trace)
    metrics: dict[str, Any] = {
        'initial_speed_m_s': v0,
        'stopped': bool(trace.stopped),
        'stopping_distance_m': _none_if_nan(distance),
        'stopping_time_s': _none_if_nan(duration),
        'ideal_distance_m': ideal,
        'distance_to_ideal': _none_if_nan(distance / ideal),
        'mu_peak': mu_peak,
        'mean_deceleration_m_s2': _none_if_nan(v0 / duration),
        'mfdd_m_s2': _none_if_nan(mfdd),
        # Along a road that changes, MFDD's window spans two surfaces: no single peak to
        # divide by.
        'mfdd_to_peak': _none_if_nan(mfdd / (mu_peak * g)) if along else None,
        'adhesion_utilisation': _none_if_nan(z_al / mu_peak) if along else None,
        'longest_lock_s': max(longest),
        'longest_lock_per_wheel_s': _per_corner(longest),
        'slip_rms': _per_corner(slip_rms),
        'max_clamp_force_N': _per_corner(trace.clamp_force_N.max(axis=0)),
        'yaw_moment_peak_N_m': float(np.abs(yaw[k0:]).max()),
        'yaw_moment_integral_N_m_s': float(np.sum(yaw[k0:]) * trace.period_s),
        'speed_all_locked_m_s': None,
        'distance_after_all_locked_m': None,
    }
    every = np.nonzero(lock.all(axis=1))[0]
    if every.size:
        k = int(every[0])
        metrics['speed_all_locked_m_s'] = float(trace.speed_m_s[k])
        if trace.stopped:
            metrics['distance_after_all_locked_m'] = float(trace.travel_m[-1]
                                                           - trace.travel_m[k])
    return metrics
