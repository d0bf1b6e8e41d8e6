"""Straight-line braking of a two-axle car on four wheels, stepped by its caller.

Chassis (longitudinal, quasi-static pitch)::

    m dv/dt = -sum_i F_x,i - F_aero - F_roll                      F_aero = rho c_d A v^2 / 2
    F_z,front = m (g l_r + a_x h) / (2 L),  F_z,rear = m (g l_f - a_x h) / (2 L)   (per wheel)

with a_x = sum F_x / m the tyres' deceleration: the load transfer follows the braking forces
at once (no pitch dynamics), and with every wheel locked the total force is mu(1) m g whatever
h is. Aerodynamic drag is taken to act at the CG's height, so it transfers no load.

Wheels (i = fl, fr, rl, rr)::

    J_i d omega_i / dt = F_x,i R - T_brake,i        F_x,i = mu(s_i, v) F_z,i
    s_i = (v - omega_i R) / max(v, omega_i R, epsilon)

The brake torque only ever opposes the rotation: a wheel it would turn backwards locks
(omega = 0) and stays locked while the brake can hold the tyre's torque. Near standstill the
wheel is stiff (d F_x / d omega = F_z mu'(s) R / v): each sub-step is linearly implicit in
omega on the stabilising part of the slope (mu' > 0), explicit on the rest, with the slip's
drift from the chassis' speed change over the sub-step included, and the chassis explicit
(docs/vehicle.md gives the stability argument). ``epsilon`` keeps the slip finite at
standstill.

Wheel-speed sensors: with ``sensor_teeth`` > 0 each wheel has a tone wheel; a reading is the
tooth pitch over the time between the first and last edge inside the window (at least the last
two edges), bounded by the pitch over the time since the last edge, so that a stopping wheel
reads down to zero. The ground-truth vehicle speed is an attribute of the model; no law reads it.
"""

from __future__ import annotations

import collections
import math
from typing import Sequence

from ewb_vehicle.params import FRONT, GRAVITY_M_S2, LEFT, VehicleParams
from ewb_vehicle.road import Road
from ewb_vehicle.tyre import TyreCurve, tyre_curve

__all__ = ['Vehicle', 'ToothSensor', 'WheelForces']


class WheelForces:
    """Slip, friction and forces of the four wheels at one state (per-corner lists)."""

    __slots__ = ('slip', 'mu', 'slope', 'slip_per_wheel_speed', 'slip_per_speed',
                 'normal_load_N', 'tyre_force_N', 'deceleration_m_s2')

    def __init__(self, slip: list[float], mu: list[float], slope: list[float],
                 slip_per_wheel_speed: list[float], slip_per_speed: list[float],
                 normal_load_N: list[float], tyre_force_N: list[float],
                 deceleration_m_s2: float) -> None:
        self.slip = slip
        self.mu = mu
        self.slope = slope                                  #: d mu / d s
        self.slip_per_wheel_speed = slip_per_wheel_speed    #: d s / d omega, s/rad
        self.slip_per_speed = slip_per_speed                #: d s / d v, s/m
        self.normal_load_N = normal_load_N
        self.tyre_force_N = tyre_force_N
        self.deceleration_m_s2 = deceleration_m_s2


class ToothSensor:
    """One wheel's tone wheel and edge timer (module docstring)."""

    def __init__(self, teeth: int, window_s: float, timer_s: float) -> None:
        if teeth < 1:
            raise ValueError(f'teeth={teeth!r}: must be >= 1')
        self.pitch_rad = 2.0 * math.pi / teeth
        self.window_s = window_s
        self.timer_s = timer_s
        self._edges: collections.deque[float] = collections.deque(maxlen=512)
        self._next_rad = self.pitch_rad

    def reset(self, angle_rad: float, speed_rad_s: float) -> None:
        """Start at ``angle_rad``, the wheel having turned at ``speed_rad_s`` until t = 0."""
        self._edges.clear()
        k = math.floor(angle_rad / self.pitch_rad)
        self._next_rad = (k + 1) * self.pitch_rad
        if speed_rad_s > 0.0:
            behind = angle_rad - k * self.pitch_rad
            for j in range(3, -1, -1):
                self._edges.append(self._tick(-(behind + j * self.pitch_rad) / speed_rad_s))

    def _tick(self, t_s: float) -> float:
        return math.floor(t_s / self.timer_s) * self.timer_s if self.timer_s > 0.0 else t_s

    def advance(self, t_s: float, h_s: float, angle_rad: float, new_angle_rad: float) -> None:
        """The wheel turned from ``angle_rad`` to ``new_angle_rad`` over [t_s, t_s + h_s]."""
        turned = new_angle_rad - angle_rad
        while new_angle_rad >= self._next_rad:
            self._edges.append(self._tick(t_s + h_s * (self._next_rad - angle_rad) / turned))
            self._next_rad += self.pitch_rad

    def read(self, t_s: float) -> float:
        """The speed reading at ``t_s``, rad/s."""
        edges = self._edges
        if len(edges) < 2:
            return 0.0
        last = edges[-1]
        n = 1
        while n < len(edges) and edges[-1 - n] > t_s - self.window_s:
            n += 1
        n = max(n, 2)
        first = edges[-n]
        speed = (n - 1) * self.pitch_rad / (last - first) if last > first else 0.0
        since = t_s - last
        if since > 0.0:
            speed = min(speed, self.pitch_rad / since)
        return speed


class Vehicle:
    """The car of :class:`VehicleParams` on a :class:`Road`; see the module docstring.

    Parameters
    ----------
    params : VehicleParams
        The car.
    road : Road
        Surfaces under the left and right wheels.
    speed_m_s : float
        Initial speed; every wheel rolls free (zero slip) at t = 0.
    tyre : str
        ``burckhardt`` or ``pacejka``.
    speed_term_s_m : float
        c4 of the tyre's speed term exp(-c4 v); 0: off.

    Notes
    -----
    The caller steps it: :meth:`step` ``(brake_torque_Nm, dt_s)`` with the four brake torques
    held over the step; :meth:`wheel_speed_measurement` is what the wheel-speed sensors read
    now. Same inputs, same outputs, bit for bit: nothing here reads a clock or draws a number.
    """

    def __init__(self, params: VehicleParams, road: Road, speed_m_s: float,
                 tyre: str = 'burckhardt', speed_term_s_m: float = 0.0) -> None:
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            raise ValueError(f'speed_m_s={speed_m_s!r}: must be > 0')
        self.params = params
        self.road = road
        self.tyre = tyre
        self.speed_term_s_m = float(speed_term_s_m)
        curves = {s: tyre_curve(s, tyre, speed_term_s_m) for s in road.surfaces}
        self.curves: dict[str, TyreCurve] = curves
        p = params
        # Road position of each wheel = travel + offset (front axle at 0 at t = 0).
        self._offset = [0.0 if FRONT[i] else -p.wheelbase_m for i in range(4)]
        self._segments: list[tuple[tuple[float, ...], tuple[TyreCurve, ...]]] = []
        for i in range(4):
            rows = road.left if LEFT[i] else road.right
            self._segments.append((tuple(x for x, _ in rows), tuple(curves[s] for _, s in rows)))
        self._inertia = [p.wheel_inertia_kg_m2(i) for i in range(4)]
        self._constants = (p.wheel_radius_m, p.slip_speed_floor_m_s, GRAVITY_M_S2,
                           p.wheelbase_m, p.cg_to_front_axle_m, p.cg_to_rear_axle_m,
                           p.cg_height_m, 0.5 * p.mass_kg / p.wheelbase_m, p.mass_kg)
        self._drag_per_v2 = 0.5 * p.air_density_kg_m3 * p.drag_coefficient * \
            p.frontal_area_m2 if p.aero_drag else 0.0
        self._rolling_N = p.rolling_resistance_coefficient * p.mass_kg * GRAVITY_M_S2 \
            if p.rolling_resistance else 0.0
        self.initial_speed_m_s = float(speed_m_s)
        self.reset()

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        p = self.params
        v0 = self.initial_speed_m_s
        self.t_s = 0.0
        self.travel_m = 0.0
        self.speed_m_s = v0
        self.wheel_speed_rad_s = [v0 / p.wheel_radius_m] * 4
        self.wheel_angle_rad = [0.0] * 4
        self._segment_index = [0] * 4
        self._next_change = [-math.inf] * 4
        self._curve_now: list[TyreCurve] = [self._segments[i][1][0] for i in range(4)]
        self.sensors: list[ToothSensor] | None = None
        if p.sensor_teeth > 0:
            self.sensors = [ToothSensor(p.sensor_teeth, p.sensor_window_s,
                                        p.sensor_timer_resolution_s) for _ in range(4)]
            for s, w in zip(self.sensors, self.wheel_speed_rad_s):
                s.reset(0.0, w)
        self.forces = self._forces()

    @property
    def stopped(self) -> bool:
        return self.speed_m_s <= self.params.standstill_speed_m_s

    def surface_under(self, corner: int) -> str:
        """The surface under wheel ``corner`` now."""
        side = 'left' if LEFT[corner] else 'right'
        return self.road.surface_at(side, self.travel_m + self._offset[corner])

    def wheel_speed_measurement(self) -> tuple[float, float, float, float]:
        """The four wheel-speed sensor readings now, rad/s (exact without a tone wheel)."""
        if self.sensors is None:
            w = self.wheel_speed_rad_s
        else:
            w = [s.read(self.t_s) for s in self.sensors]
        return w[0], w[1], w[2], w[3]

    # -- physics --------------------------------------------------------------------------------
    def _curve(self, i: int) -> TyreCurve:
        x = self.travel_m + self._offset[i]
        if x >= self._next_change[i]:
            starts, curves = self._segments[i]
            k = self._segment_index[i]
            while k + 1 < len(starts) and x >= starts[k + 1]:
                k += 1            # the car only moves forward
            self._segment_index[i] = k
            self._next_change[i] = starts[k + 1] if k + 1 < len(starts) else math.inf
            self._curve_now[i] = curves[k]
        return self._curve_now[i]

    def _forces(self) -> WheelForces:
        v = self.speed_m_s
        radius, floor, g, length, lf, lr, h, half, mass = self._constants
        slip, mu, slope = [0.0] * 4, [0.0] * 4, [0.0] * 4
        ds_dw, ds_dv = [0.0] * 4, [0.0] * 4
        travel = self.travel_m
        for i in range(4):
            wr = self.wheel_speed_rad_s[i] * radius
            if v >= wr and v >= floor:          # braking: s = 1 - omega R / v
                s = (v - wr) / v
                ds_dw[i], ds_dv[i] = -radius / v, wr / (v * v)
            elif wr > v and wr >= floor:        # driven: s = v / (omega R) - 1
                s = (v - wr) / wr
                ds_dw[i], ds_dv[i] = -v * radius / (wr * wr), 1.0 / wr
            else:                               # near standstill: over epsilon
                s = (v - wr) / floor
                ds_dw[i], ds_dv[i] = -radius / floor, 1.0 / floor
            slip[i] = s
            curve = self._curve(i) if travel + self._offset[i] >= self._next_change[i] \
                else self._curve_now[i]
            mu[i], slope[i] = curve.mu_and_slope(s, v)
        mu_front, mu_rear = mu[0] + mu[1], mu[2] + mu[3]
        # sum mu_i F_z,i = m a_x with F_z from a_x: linear in a_x, solved exactly.
        a_x = g * (mu_front * lr + mu_rear * lf) / (2.0 * length) \
            / (1.0 - h * (mu_front - mu_rear) / (2.0 * length))
        fz_front = half * (g * lr + a_x * h)
        fz_rear = half * (g * lf - a_x * h)
        fz_front = fz_front if fz_front > 0.0 else 0.0
        fz_rear = fz_rear if fz_rear > 0.0 else 0.0
        fz = [fz_front, fz_front, fz_rear, fz_rear]
        fx = [mu[0] * fz_front, mu[1] * fz_front, mu[2] * fz_rear, mu[3] * fz_rear]
        resist = 0.0
        if v > 0.0:
            resist = self._drag_per_v2 * v * v + self._rolling_N
        decel = (fx[0] + fx[1] + fx[2] + fx[3] + resist) / mass
        return WheelForces(slip, mu, slope, ds_dw, ds_dv, fz, fx, decel)

    def step(self, brake_torque_Nm: Sequence[float], dt_s: float) -> None:
        """Advance by ``dt_s`` with the four brake torques (N m, >= 0) held over it."""
        torque = [float(x) for x in brake_torque_Nm]
        if len(torque) != 4:
            raise ValueError(f'brake_torque_Nm must have 4 values, got {len(torque)}')
        for c, x in zip(('fl', 'fr', 'rl', 'rr'), torque):
            if not (math.isfinite(x) and x >= 0.0):
                raise ValueError(f'brake_torque_Nm[{c}]={x!r}: must be a finite number >= 0')
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f'dt_s={dt_s!r}: must be > 0')
        n = self.params.wheel_substeps
        h = dt_s / n
        t0 = self.t_s
        for k in range(n):
            self._substep(torque, t0 + k * h, h)
        self.t_s = t0 + dt_s

    def _substep(self, torque: list[float], t_s: float, h: float) -> None:
        p = self.params
        f = self.forces
        radius = p.wheel_radius_m
        v = self.speed_m_s
        v_new = v - h * f.deceleration_m_s2
        if v_new < 0.0:
            v_new = 0.0
        for i in range(4):
            w = self.wheel_speed_rad_s[i]
            # Linearly implicit in omega on the stabilising part of the tyre's slope
            # (d(F_x R)/d omega = F_z mu' R ds/domega < 0 where mu' > 0), with the slip's
            # drift from the chassis' speed change over the sub-step taken in: without it the
            # stiff wheel lags its moving equilibrium by a sub-step, a force error of order
            # F_z mu' a h / v.
            gain = f.normal_load_N[i] * f.slope[i] * radius
            stiff = -gain * f.slip_per_wheel_speed[i] if f.slope[i] > 0.0 else 0.0
            drift = gain * f.slip_per_speed[i] * (v_new - v)
            w_new = w + h * (f.tyre_force_N[i] * radius - torque[i] + drift) \
                / (self._inertia[i] + h * stiff)
            if w_new < 0.0:
                w_new = 0.0       # the brake holds the wheel; it never turns it backwards
            self.wheel_speed_rad_s[i] = w_new
            angle = self.wheel_angle_rad[i]
            new_angle = angle + 0.5 * (w + w_new) * h
            self.wheel_angle_rad[i] = new_angle
            if self.sensors is not None and new_angle > angle:
                self.sensors[i].advance(t_s, h, angle, new_angle)
        self.travel_m += 0.5 * (v + v_new) * h
        self.speed_m_s = v_new
        self.forces = self._forces()
