"""Vehicle node (``ewb-vehicle``; ``ros2 run ewb_vehicle vehicle``): the car and its four corner
plants in one process.

The chassis, wheels, tyres and wheel-speed sensors (:mod:`ewb_vehicle.vehicle`) and one
:class:`ewb_plant.core.PlantCore` per corner are one source for the pacer (lockstep or
realtime: :mod:`ewb_runtime.pacer`). Each corner's plant is served as a corner plant node
serves it: under that node's name (``/fl/ewb_plant``, its own status on ``/diagnostics``,
hardware_id the corner), with the same topics in the corner's namespace, types, QoS, stamps and
command rules (:class:`ewb_plant.plant_node.PlantWriters`, :func:`~ewb_plant.plant_node.
take_command`) - four unchanged controller nodes drive it. Per period k:

* publish every corner's encoder sample of t_k, the wheel-speed sensors' readings (what
  ``ewb-abs`` answers with the demands stamped t_k+1), every corner's ground truth, the car's
  (odometry, acceleration, the wheels, the tyres) and ``/clock``;
* wait for every corner's answer (``lockstep_awaits``: ``fl/command`` ...; the launcher takes
  out a corner whose controller it killed or stopped);
* step: each plant's driver decides, the plants step, the brake torques of the clamp forces at
  t_k (:func:`ewb_vehicle.run.brake_torques`) step the car - the coupling of
  :func:`ewb_vehicle.run.simulate_stop`, period for period.

The stop's options are the parameters of ``ewb-sim vehicle``'s options (text, read by
:func:`ewb_vehicle.spec.spec_from_parameters`); the plants' faults of ``fault`` act in their
ports. The run ends one period after the car is at rest (or at ``max_time``), with the
end-of-run marker on every encoder.
"""

from __future__ import annotations

import time
from typing import Any, Iterable

from rclpy.node import Node
from std_srvs.srv import Trigger

from ewb_msgs_py import cdr, interface as ifc
from ewb_plant.core import PlantCore, PlantOutputs
from ewb_plant.driver import DriverConfig
from ewb_plant.friction import ConstantMu
from ewb_plant.plant_node import PlantWriters, take_command, wait_for_start
from ewb_runtime.config import CommonConfig
from ewb_runtime.faults import Fault, for_corner, parse_faults
from ewb_runtime.node import node_parts
from ewb_runtime.pacer import Pacer, PacerConfig, make_pacer
from ewb_runtime.parameters import ParamSpec, config_from_values, specs_of
from ewb_runtime.reporter import StatusReporter
from ewb_vehicle.config import OPTION_DOCS, VehicleNodeConfig
from ewb_vehicle.params import CORNERS
from ewb_vehicle.run import brake_torques, stop_steps
from ewb_vehicle.spec import VehicleSpec, spec_from_parameters

__all__ = ['VehicleNode', 'CornerPlant', 'main', 'vehicle_specs', 'option_specs',
           'read_spec', 'COMMAND']

#: The input a period awaits of a corner: ``<corner>/command``.
COMMAND = '{}/command'


#: Options a number may be given for (``-p speed_kmh:=80``); it is read as its text.
_NUMBERS = ('speed_kmh', 'speed_term', 'mu', 'eta', 'sensor_teeth', 'rate', 'max_time',
            'fault_seed')


def option_specs() -> list[ParamSpec]:
    """The stop's options as read-only text parameters ('' for an option's default)."""
    return [ParamSpec(name, '', doc, number_or_string=name in _NUMBERS)
            for name, doc in OPTION_DOCS.items()]


def pacer_specs() -> list[ParamSpec]:
    """The pacer's parameters but its rate: the stop's ``rate`` sets it."""
    return [s for s in specs_of(PacerConfig) if s.name != 'rate_hz']


def vehicle_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *pacer_specs(), *specs_of(VehicleNodeConfig),
            *specs_of(DriverConfig), *option_specs()]


def read_spec(values: dict[str, Any]) -> tuple[VehicleSpec, PacerConfig]:
    """The stop and the pacer's configuration of the parameters (ValueError naming one)."""
    spec = spec_from_parameters({k: v for k, v in values.items() if k in OPTION_DOCS})
    return spec, config_from_values(PacerConfig, values, rate_hz=spec.rate_hz)


class CornerPlant(Node):
    """One corner's plant as the vehicle serves it: the corner plant node's name, status,
    topics and command rules; stepped by the vehicle."""

    def __init__(self, corner: str, pacer: Pacer, spec: VehicleSpec, driver: DriverConfig,
                 faults: Iterable[Fault], cfg: VehicleNodeConfig, clear_s: float) -> None:
        super().__init__('ewb_plant', namespace=f'/{corner}', start_parameter_services=False)
        me = self.get_fully_qualified_name()
        self.corner, self.pacer, self.await_name = corner, pacer, COMMAND.format(corner)
        self.status = StatusReporter(self, corner, clear_s, self._ok_message, self._values)
        i = CORNERS.index(corner)
        self.core = PlantCore(spec.ewb(), driver, ConstantMu(spec.pad_mu[i]),
                              spec.screw_efficiency[i], spec.period_s, self.status,
                              ifc.topic_in(corner, 'ewb_controller'), faults, spec.fault_seed,
                              cfg.clock_period_s)
        self.writers = PlantWriters(self.status, me, pacer.control_qos,
                                    self.core.sim.has_supply_model)
        self.sub_voltage = pacer.subscribe(ifc.Vector3Stamped,
                                           ifc.topic_in(corner, ifc.MOTOR_VOLTAGE),
                                           pacer.control_qos, self.on_voltage)
        self.running, self.finished_run = False, False

    def connected(self) -> bool:
        return self.writers.encoder.get_subscription_count() > 0 \
            and self.sub_voltage.get_publisher_count() > 0

    def on_voltage(self, data: bytes, info: dict[str, Any]) -> None:
        t_ns = take_command(self.core, data, info, self.pacer.time.now())
        if t_ns is not None:
            self.pacer.answered((self.await_name, t_ns))

    def _ok_message(self) -> str:
        return 'finished' if self.finished_run else 'running' if self.running else \
            'waiting for start'

    def _values(self) -> dict[str, Any]:
        core = self.core
        return {**core.counts, 'mode': self.pacer.cfg.mode, 'sim_time_s': core.t_s,
                'clamp_force_N': core.sim.clamp_force_N,
                'pad_mu': core.sim.pad_mu_profile(core.t_s), 'driver': core.driver.mode.value,
                'command_source': core.gate.bound or ''}


class VehicleNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_vehicle')
        self.params, self.status, common = node_parts(
            self, vehicle_specs(), self._ok_message, self._values, self._validate, self._apply)
        spec, pace = read_spec(self.params.values)
        self.cfg: VehicleNodeConfig = self.params.config(VehicleNodeConfig)
        self.pacer = make_pacer(self, self.status, pace, common,
                                [COMMAND.format(c) for c in CORNERS], ifc.CLOCK)
        faults = parse_faults(list(spec.faults))
        self.companions = [CornerPlant(c, self.pacer, spec, self.params.config(DriverConfig),
                                       for_corner(faults, c), self.cfg, common.status_clear_s)
                           for c in CORNERS]
        self.vehicle = spec.make_vehicle()
        self.period_s = spec.period_s
        self.steps_total = stop_steps(self.vehicle, spec.period_s, spec.max_time_s)
        q, pub, me = self.pacer.control_qos, self.status.publisher, \
            self.get_fully_qualified_name()
        self.pub_speed = pub(ifc.JointState, ifc.WHEEL_SPEED, q)
        self.pub_wheels = pub(ifc.JointState, ifc.WHEEL_STATE, q)
        self.pub_odometry = pub(ifc.Odometry, ifc.ODOMETRY, q)
        self.pub_accel = pub(ifc.AccelStamped, ifc.ACCELERATION, q)
        self.pub_tyre = [pub(ifc.Vector3Stamped, ifc.topic_in(c, ifc.TYRE), q) for c in CORNERS]
        self.encode_speed = cdr.JointStateWriter(me, ifc.WHEEL_JOINTS, velocity=True)
        self.encode_wheels = cdr.JointStateWriter(me, ifc.WHEEL_JOINTS, position=True,
                                                  velocity=True, effort=True)
        self.encode_odometry, self.encode_accel = cdr.OdometryWriter(), cdr.AccelWriter(me)
        self.encode_vector = cdr.Vector3Writer(me)
        self.create_service(Trigger, ifc.START_SERVICE, self._on_start)
        self.torque = [0.0] * 4
        self.started, self.finished_run, self.t_run = False, False, 0.0
        self.get_logger().info(f'EWB vehicle: {pace.mode}, {pace.rate_hz:g} Hz, '
                               f'{spec.road().describe()}, {spec.speed_kmh:g} km/h, '
                               f'mu_p {spec.pad_mu}, eta_p {spec.screw_efficiency}')

    # -- parameters -----------------------------------------------------------------------------
    def _validate(self, values: dict[str, Any]) -> None:
        read_spec(values)
        config_from_values(DriverConfig, values)

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        self.pacer.apply_parameters(changed)

    # -- diagnostics ----------------------------------------------------------------------------
    def _ok_message(self) -> str:
        return 'finished' if self.finished_run else 'running' if self.started else \
            'waiting for start'

    def _values(self) -> dict[str, Any]:
        v = self.vehicle
        return {**self.pacer.values(), 'speed_m_s': v.speed_m_s, 'travel_m': v.travel_m,
                'stopped': v.stopped, 'steps': self.companions[0].core.k,
                'run_wall_s': round(time.monotonic() - self.t_run if self.started else 0.0, 6)}

    def _on_start(self, request: Any, response: Any) -> Any:
        self.started = True
        response.success, response.message = True, 'started'
        return response

    def connected(self) -> bool:
        return all(c.connected() for c in self.companions)

    # -- the pacer's source ---------------------------------------------------------------------
    def publish_period(self, t_ns: int, wire_ns: int) -> Iterable[tuple[str, int]]:
        keys: list[tuple[str, int]] = []
        outs: list[PlantOutputs] = []
        for c in self.companions:        # the encoders first: what the controllers wait for
            out = c.core.outputs(wire_ns)
            keys += [(c.await_name, stamp) for stamp in c.writers.publish_encoder(out)]
            outs.append(out)
        v = self.vehicle
        self.pub_speed.publish(self.encode_speed(wire_ns, *v.wheel_speed_measurement()))
        for c, out in zip(self.companions, outs):
            c.writers.publish_truth(out, wire_ns)
        self.torque = brake_torques(v.params, [out.brake_force_N for out in outs])
        f = v.forces
        self.pub_wheels.publish(self.encode_wheels(wire_ns, *v.wheel_angle_rad,
                                                   *v.wheel_speed_rad_s, *self.torque))
        self.pub_odometry.publish(self.encode_odometry(wire_ns, v.travel_m, v.speed_m_s))
        self.pub_accel.publish(self.encode_accel(wire_ns, -f.deceleration_m_s2))
        for i, tyre in enumerate(self.pub_tyre):
            tyre.publish(self.encode_vector(wire_ns, f.slip[i], f.tyre_force_N[i],
                                            f.normal_load_N[i]))
        if outs[0].clock_ns is not None:
            self.pacer.publish_clock(outs[0].clock_ns)
        return keys

    def step(self, now_s: float) -> None:
        for c in self.companions:
            c.core.step(now_s)
        self.vehicle.step(self.torque, self.period_s)

    def finished(self) -> bool:
        return self.vehicle.stopped or self.companions[0].core.k >= self.steps_total

    # -- the run --------------------------------------------------------------------------------
    def run(self) -> None:
        failed = True
        try:
            if wait_for_start(self):
                self.get_logger().info('simulation started')
                self.t_run = time.monotonic()
                for c in self.companions:
                    c.running = True
                self.pacer.run_source(self, name_of=lambda key: str(key[0]))
                self.finished_run = self.finished()
            failed = False
        finally:
            word = 'finished' if self.finished_run else 'stopped'
            for c in self.companions:
                c.writers.end_of_run(c.core)
                c.finished_run = self.finished_run
                c.status.finish(word, failed)
            if self.finished_run:
                self.status.info(f'finished after {self.companions[0].core.k} steps: '
                                 f'{self.vehicle.travel_m:.3f} m')
            self.status.finish(word, failed)

    def keep_running(self) -> bool:
        return self.cfg.linger or not self.finished_run


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(VehicleNode, args)


if __name__ == '__main__':
    main()
