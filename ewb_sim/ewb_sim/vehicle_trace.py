"""A vehicle stop's trace from the messages a ROS run leaves (its bag): the rows of
:func:`ewb_vehicle.run.simulate_stop`, the same numbers.

Plain Python and numpy (no rclpy): serialized CDR per resolved topic name, in any order. Row k
gathers what is stamped t_k - the car's ground truth (``/vehicle/odometry``,
``/vehicle/acceleration``, ``/vehicle/wheel_state``, each corner's ``vehicle/tyre``), the
sensors' readings (``/vehicle/wheel_speed``), what the ABS saw (``/vehicle/abs_reference``,
``vehicle/abs``), the demand the corners answered (``ewb/clamp_force_demand``, stamped with the
time it applies from) and the plants' clamp forces (``ewb/clamp_force``) - and the voltage the
driver applied over [t_k, t_k+1), which the plant reports with its sample of t_k+1
(``ewb/plant/motor``). The trace has a row per odometry sample (the vehicle publishes one per
period, up to the period after the car stopped).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from ewb_msgs_py import cdr
from ewb_msgs_py.names import (ABS_REFERENCE, ABS_STATE, ACCELERATION, CLAMP_FORCE,
                               CLAMP_FORCE_DEMAND, ODOMETRY, PLANT_MOTOR, TYRE, WHEEL_SPEED,
                               WHEEL_STATE, corner_of_topic, relative_topic)

__all__ = ['VehicleTraceAssembler', 'TRACE_TOPICS']

#: What a vehicle trace is made of (relative names: in every corner).
TRACE_TOPICS = (ODOMETRY, ACCELERATION, WHEEL_STATE, WHEEL_SPEED, ABS_REFERENCE, TYRE,
                ABS_STATE, CLAMP_FORCE_DEMAND, CLAMP_FORCE, PLANT_MOTOR)


class VehicleTraceAssembler:
    """Feed :meth:`add` every message of the run; :meth:`trace` gives the VehicleTrace.

    Parameters
    ----------
    spec : ewb_vehicle.spec.VehicleSpec
        The stop (its car, road and period; the trace carries them).
    """

    def __init__(self, spec: Any) -> None:
        from ewb_vehicle.params import CORNERS
        from ewb_vehicle.run import QUADS, SCALARS
        self.spec = spec
        self.period_ns = int(round(spec.period_s * 1e9))
        self.width = len(SCALARS) + 4 * len(QUADS)
        col = {name: i for i, name in enumerate(SCALARS)}
        col.update({name: len(SCALARS) + 4 * j for j, name in enumerate(QUADS)})
        self._col = col
        self._corner = {c: i for i, c in enumerate(CORNERS)}
        self.rows: dict[int, np.ndarray] = {}
        self.phases: dict[int, np.ndarray] = {}
        self.n_odometry = 0
        self._handlers: dict[str, Callable[[str, bytes], None]] = {
            ODOMETRY: self._odometry, ACCELERATION: self._acceleration,
            WHEEL_STATE: self._wheel_state, WHEEL_SPEED: self._wheel_speed,
            ABS_REFERENCE: self._reference, TYRE: self._tyre, ABS_STATE: self._abs,
            CLAMP_FORCE_DEMAND: self._demand, CLAMP_FORCE: self._clamp, PLANT_MOTOR: self._motor}

    def _row(self, t_ns: int) -> np.ndarray:
        k = t_ns // self.period_ns
        row = self.rows.get(k)
        if row is None:
            row = self.rows[k] = np.full(self.width, math.nan)
            row[0] = k * self.spec.period_s
        return row

    def add(self, topic: str, data: bytes) -> None:
        try:
            rel = relative_topic(topic)
        except KeyError:
            return
        handler = self._handlers.get(rel)
        if handler is not None:
            handler(topic, data)

    # -- the car --------------------------------------------------------------------------------
    def _odometry(self, topic: str, data: bytes) -> None:
        t_ns, _, x, vx = cdr.decode_odometry(data)
        row = self._row(t_ns)
        row[self._col['travel_m']], row[self._col['speed_m_s']] = x, vx
        self.n_odometry += 1

    def _acceleration(self, topic: str, data: bytes) -> None:
        t_ns, _, ax, _, _ = cdr.decode_wrench_force(data)
        self._row(t_ns)[self._col['deceleration_m_s2']] = -ax

    def _wheel_state(self, topic: str, data: bytes) -> None:
        t_ns, _, _, _, velocity, effort = cdr.decode_joint_state(data)
        row = self._row(t_ns)
        row[self._quad('wheel_speed_rad_s')] = velocity
        row[self._quad('brake_torque_Nm')] = effort

    def _wheel_speed(self, topic: str, data: bytes) -> None:
        t_ns, _, _, _, velocity, _ = cdr.decode_joint_state(data)
        self._row(t_ns)[self._quad('wheel_speed_measured_rad_s')] = velocity

    def _reference(self, topic: str, data: bytes) -> None:
        t_ns, _, speed_hat, _, pedal = cdr.decode_vector3(data)
        row = self._row(t_ns)
        row[self._col['speed_hat_m_s']], row[self._col['pedal_N']] = speed_hat, pedal

    def _quad(self, name: str) -> slice:
        i = self._col[name]
        return slice(i, i + 4)

    # -- per corner -----------------------------------------------------------------------------
    def _put(self, topic: str, t_ns: int, *pairs: tuple[str, float]) -> None:
        corner = self._corner.get(corner_of_topic(topic))
        if corner is None or t_ns < 0:
            return
        row = self._row(t_ns)
        for name, value in pairs:
            row[self._col[name] + corner] = value

    def _tyre(self, topic: str, data: bytes) -> None:
        t_ns, _, slip, force, load = cdr.decode_vector3(data)
        self._put(topic, t_ns, ('slip', slip), ('tyre_force_N', force), ('normal_load_N', load))

    def _abs(self, topic: str, data: bytes) -> None:
        t_ns, _, slip_hat, phase, _ = cdr.decode_vector3(data)
        self._put(topic, t_ns, ('slip_hat', slip_hat))
        corner = self._corner.get(corner_of_topic(topic))
        if corner is not None:
            k = t_ns // self.period_ns
            self.phases.setdefault(k, np.zeros(4, dtype=np.int8))[corner] = int(phase)

    def _demand(self, topic: str, data: bytes) -> None:
        t_ns, _, value, _ = cdr.decode_wrench(data)
        self._put(topic, t_ns, ('demand_N', value))

    def _clamp(self, topic: str, data: bytes) -> None:
        t_ns, _, value, _ = cdr.decode_wrench(data)
        self._put(topic, t_ns, ('clamp_force_N', value))

    def _motor(self, topic: str, data: bytes) -> None:
        t_ns, _, _, volts, _ = cdr.decode_vector3(data)
        # The report of the step that ended at its stamp: the voltage of the period before.
        self._put(topic, t_ns - self.period_ns, ('voltage_V', volts))

    # -- the result -----------------------------------------------------------------------------
    def trace(self) -> Any:
        """The VehicleTrace of the rows 0 .. n-1, n the odometry samples seen."""
        from ewb_vehicle.run import trace_from_rows
        n = self.n_odometry
        data = np.full((n, self.width), math.nan)
        phases = np.zeros((n, 4), dtype=np.int8)
        for k in range(n):
            if k in self.rows:
                data[k] = self.rows[k]
            if k in self.phases:
                phases[k] = self.phases[k]
        vehicle = self.spec.make_vehicle()
        stopped = bool(n) and data[-1, self._col['speed_m_s']] <= \
            vehicle.params.standstill_speed_m_s
        return trace_from_rows(data, phases, vehicle, self.spec.period_s, stopped)
