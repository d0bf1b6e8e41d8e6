"""One straight-line stop: vehicle, anti-lock law and four corners coupled per control period.

Per period k (t_k = k T)::

    clamp forces at t_k          -> brake torques n_faces max(mu_p F_N, 0) r_eff, held over
                                    [t_k, t_k+1) (the pads push, they never pull)
    wheel-speed sensors at t_k   -> anti-lock law -> demands that apply from t_k+1 (one period
                                    of ECU delay; period 0 gets the pedal-only demand)
    corners step with the demands that apply at t_k  -> plants at t_k+1
    vehicle steps with the torques                     -> vehicle at t_k+1

The run ends one period after the car comes to a standstill, or at ``max_time_s``.

The vehicle node (``ewb-vehicle``) steps the same car with the same coupling
(:func:`brake_torques`, :func:`stop_steps`) and a bag of its run gives the same rows
(:func:`trace_from_rows`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from ewb_controller.demand_profiles import parse_demand_profile
from ewb_vehicle.abs import AbsLaw, Phase, WheelSpeeds
from ewb_vehicle.corners import Corner
from ewb_vehicle.params import GRAVITY_M_S2, VehicleParams
from ewb_vehicle.road import Road
from ewb_vehicle.vehicle import Vehicle

__all__ = ['VehicleTrace', 'simulate_stop', 'PHASES', 'PHASE_CODE', 'brake_torques', 'stop_steps',
           'trace_from_rows', 'SCALARS', 'QUADS']

#: Phase codes of :attr:`VehicleTrace.phase`: ``PHASES[code]``.
PHASES = tuple(Phase)
PHASE_CODE = {ph: k for k, ph in enumerate(PHASES)}
#: A row of the trace: these scalars, then four values (fl fr rl rr) of each of QUADS.
SCALARS = ('t_s', 'pedal_N', 'speed_m_s', 'travel_m', 'deceleration_m_s2', 'speed_hat_m_s')
QUADS = ('wheel_speed_rad_s', 'wheel_speed_measured_rad_s', 'slip', 'slip_hat', 'demand_N',
         'clamp_force_N', 'brake_torque_Nm', 'tyre_force_N', 'normal_load_N', 'voltage_V')


@dataclasses.dataclass(frozen=True)
class VehicleTrace:
    """A stop sampled at every period; per-corner arrays have shape (n, 4), fl fr rl rr.

    ``demand_N[k]`` is the demand the corners answered at ``t_s[k]``; ``brake_torque_Nm[k]``
    is held over [t_k, t_k+1), and so is ``voltage_V[k]``, the motor driver's voltage (NaN for
    the ideal actuator and after the last row). Vehicle quantities are ground truth except
    ``speed_hat_m_s``, ``slip_hat`` and ``wheel_speed_measured_rad_s`` (what the law saw).
    """

    t_s: np.ndarray
    pedal_N: np.ndarray
    speed_m_s: np.ndarray
    travel_m: np.ndarray
    deceleration_m_s2: np.ndarray
    speed_hat_m_s: np.ndarray
    wheel_speed_rad_s: np.ndarray
    wheel_speed_measured_rad_s: np.ndarray
    slip: np.ndarray
    slip_hat: np.ndarray
    demand_N: np.ndarray
    clamp_force_N: np.ndarray
    brake_torque_Nm: np.ndarray
    tyre_force_N: np.ndarray
    normal_load_N: np.ndarray
    voltage_V: np.ndarray
    phase: np.ndarray
    params: VehicleParams
    road: Road
    tyre: str
    speed_term_s_m: float
    period_s: float
    stopped: bool

    @property
    def initial_speed_m_s(self) -> float:
        return float(self.speed_m_s[0])

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def brake_torques(params: VehicleParams, brake_force_N: Sequence[float]) -> list[float]:
    """The four brake torques n_faces max(mu_p F_N, 0) r_eff from the corners' brake forces
    (the pads push, they never pull), N m."""
    return [max(f, 0.0) * params.brake_torque_per_force_m(i) for i, f in enumerate(brake_force_N)]


def stop_steps(vehicle: Vehicle, period_s: float, max_time_s: float | None = None) -> int:
    """The periods a stop may last: ``max_time_s``, or (None) twice the locked-wheel stop on
    the slipperiest surface of the road, plus 2 s."""
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f'period_s={period_s!r}: must be > 0')
    if max_time_s is None:
        lowest = min(c.peak_mu() for c in vehicle.curves.values())
        max_time_s = 2.0 * vehicle.speed_m_s / (max(lowest, 0.01) * GRAVITY_M_S2) + 2.0
    return int(math.ceil(max_time_s / period_s))


def trace_from_rows(data: np.ndarray, phases: np.ndarray, vehicle: Vehicle, period_s: float,
                    stopped: bool) -> VehicleTrace:
    """The trace of rows laid out as :data:`SCALARS` then four of each of :data:`QUADS`
    (``data`` of shape (n, 6 + 40)) and their phase codes (n, 4)."""
    n = len(SCALARS)
    scalars = {name: data[:, i] for i, name in enumerate(SCALARS)}
    quads = {name: data[:, n + 4 * j:n + 4 * j + 4] for j, name in enumerate(QUADS)}
    return VehicleTrace(**scalars, **quads, phase=np.asarray(phases, dtype=np.int8),
                        params=vehicle.params, road=vehicle.road, tyre=vehicle.tyre,
                        speed_term_s_m=vehicle.speed_term_s_m, period_s=float(period_s),
                        stopped=bool(stopped))


def simulate_stop(vehicle: Vehicle, corners: Sequence[Corner], law: AbsLaw,
                  pedal: str | Callable[[float], float], period_s: float = 1e-3,
                  max_time_s: float | None = None) -> VehicleTrace:
    """Brake ``vehicle`` to a standstill; see the module docstring for the coupling.

    Parameters
    ----------
    vehicle : Vehicle
        At its initial state (it is stepped in place).
    corners : sequence of 4 Corner
        fl, fr, rl, rr, released at t = 0.
    law : AbsLaw
        Distribution and anti-lock law (``PassThrough`` for ``--abs off``).
    pedal : str or callable
        The pedal's front clamp-force demand in N: a profile spec of
        ``ewb_controller.demand_profiles`` or a function of t in s.
    period_s : float
        The control period T.
    max_time_s : float or None
        Give up after this long; None: twice the locked-wheel stop on the slipperiest surface
        of the road, plus 2 s.
    """
    if len(corners) != 4:
        raise ValueError(f'corners: need 4 (fl, fr, rl, rr), got {len(corners)}')
    steps = stop_steps(vehicle, period_s, max_time_s)
    pedal_of = parse_demand_profile(pedal) if isinstance(pedal, str) else pedal
    p = vehicle.params
    rows: list[list[float]] = []
    phases: list[tuple[int, ...]] = []
    demand = tuple(law.pedal_only(pedal_of(0.0)))
    nan4 = [math.nan] * 4
    k = 0
    while True:
        t = k * period_s
        pedal_now = float(pedal_of(t))
        clamp = [c.clamp_force_N for c in corners]
        torque = brake_torques(p, [c.brake_force_N for c in corners])
        measured = vehicle.wheel_speed_measurement()
        out = law.update(t, WheelSpeeds(measured), pedal_now)
        f = vehicle.forces
        rows.append([t, pedal_now, vehicle.speed_m_s, vehicle.travel_m, f.deceleration_m_s2,
                     out.vehicle_speed_hat_m_s, *vehicle.wheel_speed_rad_s, *measured,
                     *f.slip, *out.slip_hat, *demand, *clamp, *torque, *f.tyre_force_N,
                     *f.normal_load_N, *nan4])
        phases.append(tuple(PHASE_CODE[ph] for ph in out.phase))
        if vehicle.stopped or k >= steps:
            for corner, d in zip(corners, demand):
                finish = getattr(corner, 'finish', None)
                if finish is not None:
                    finish(t, d)       # a supervised corner answers what it published
            break
        for corner, d in zip(corners, demand):
            corner.step(t, d)
        rows[-1][-4:] = [getattr(c, 'voltage_V', math.nan) for c in corners]
        vehicle.step(torque, period_s)
        demand = out.clamp_force_demand_N
        k += 1
    return trace_from_rows(np.asarray(rows, dtype=float), np.asarray(phases), vehicle,
                           period_s, vehicle.stopped)
