"""Plant node: the full-model EWB behind its motor driver, on ROS 2 (``ewb-plant``;
``ros2 run ewb_plant plant``).

An adapter: messages, parameters and time around :class:`ewb_plant.core.PlantCore` (simulator,
driver supervision, the plant's own fault ports); when each period is done is its pacer's
business (:mod:`ewb_runtime.pacer`: lockstep or realtime). Commands pass the core's rules (the
bound controller only, answers to a published sample only, finite and plausible; a stale one is
never applied - the driver releases; the over-force guard keeps the clamp force below
``max_clamp_force_N``). The run starts when ``autostart`` finds a controller (an encoder reader
and a voltage writer) or when ``~/start`` is called; after ``duration_s`` the plant sends the
end-of-run marker and exits (``linger`` keeps it up).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Iterable

from rclpy.node import Node
from std_srvs.srv import Trigger

from ewb_msgs_py import cdr, interface as ifc
from ewb_plant.config import PlantConfig
from ewb_plant.core import PlantCore, PlantOutputs
from ewb_plant.driver import DriverConfig
from ewb_plant.friction import parse_mu_profile
from ewb_plant.params import EFFECT_KEYS, EWBParams, ParameterError, load_params
from ewb_plant.validation import check_plant_values
from ewb_runtime.config import CommonConfig, resolve_name
from ewb_runtime.faults import for_corner, parse_faults
from ewb_runtime.pacer import PacerConfig, make_pacer
from ewb_runtime.node import node_parts
from ewb_runtime.parameters import ParamSpec, specs_of
from ewb_runtime.process import running
from ewb_runtime.roundtrips import RoundTrips

__all__ = ['PlantNode', 'PlantWriters', 'take_command', 'wait_for_start', 'main', 'plant_specs']


def effect_specs() -> list[ParamSpec]:
    """The parameter file's actuator effects as parameters: each one set away from its default
    overrides the file (tables as YAML text, ``[[x, y], ...]``)."""
    out = []
    for f in dataclasses.fields(EWBParams):
        if f.name in EFFECT_KEYS:
            table = f.metadata.get('kind') is tuple
            out.append(ParamSpec(f.name, '' if table else f.default,
                                 f'{f.metadata["doc"]} Overrides the parameter file when set.'))
    return out


def plant_params(values: dict[str, Any]) -> EWBParams:
    """The parameter file with the effect parameters that were set (ParameterError naming one)."""
    import yaml
    params = load_params(values['params_file'] or None)
    changes: dict[str, Any] = {}
    for spec in effect_specs():
        value = values[spec.name]
        if value == spec.default:
            continue
        if spec.default == '':
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                raise ParameterError(spec.name, value, 'not a YAML list of [x, y] rows') \
                    from None
        changes[spec.name] = value
    return params.replace(**changes) if changes else params


def wait_for_start(node: Any) -> bool:
    """Until ``~/start`` is called, or (``autostart``) ``node.connected()`` - its controllers
    are there - and discovery has settled a moment; False if stopping."""
    from ewb_plant.discretize import warm_up
    warm_up()
    ready_since = None
    while running() and not node.started:
        if node.cfg.autostart and node.connected():
            ready_since = ready_since or time.monotonic()
            node.started = time.monotonic() - ready_since > 0.2
        node.pacer.spin(0.02)
    return running()


class PlantWriters:
    """The topics a corner's plant publishes every period, in the namespace of the node whose
    status reporter makes them (each reader match goes into its status), with their writers
    tagged ``source`` (the plant's fully qualified name)."""

    def __init__(self, status: Any, source: str, qos: Any, supply: bool) -> None:
        pub = status.publisher
        self.encoder = pub(ifc.JointState, ifc.ENCODER, qos)
        self.force = pub(ifc.WrenchStamped, ifc.CLAMP_FORCE, qos)
        self.mu = pub(ifc.Vector3Stamped, ifc.PAD_MU, qos)
        self.motor = pub(ifc.Vector3Stamped, ifc.PLANT_MOTOR, qos)
        self.supply = pub(ifc.Vector3Stamped, ifc.SUPPLY_VOLTAGE, qos) if supply else None
        self.source = source
        self.encode_encoder = cdr.EncoderWriter(source)
        self.encode_wrench = cdr.WrenchWriter(ifc.PAD_FRAME)
        self.encode_vector = cdr.Vector3Writer(source)

    def publish_encoder(self, out: PlantOutputs) -> list[int]:
        """The encoder samples of the period (what a controller waits for: first); their
        stamps."""
        for e in out.encoder:
            self.encoder.publish(self.encode_encoder(e.stamp_ns, e.motor_angle_rad,
                                                     e.motor_rate_rad_s))
        return [e.stamp_ns for e in out.encoder]

    def publish_truth(self, out: PlantOutputs, wire_ns: int) -> None:
        """Ground truth and the motor's report of the step that ended at the period."""
        self.force.publish(self.encode_wrench(wire_ns, out.clamp_force_N, out.brake_force_N))
        self.mu.publish(self.encode_vector(wire_ns, out.pad_mu))
        self.motor.publish(self.encode_vector(wire_ns, out.current_A, out.voltage_applied_V,
                                              out.step_energy_J))
        if self.supply is not None:
            self.supply.publish(self.encode_vector(wire_ns, out.supply_voltage_V,
                                                   out.current_limit_A))

    def end_of_run(self, core: PlantCore) -> None:
        """In-band end of the stream: the controller reads the silence after it as the end."""
        self.encoder.publish(cdr.encode_end_of_run(core.end_of_run_stamp(), self.source))


def take_command(core: PlantCore, data: bytes, info: dict[str, Any], now_s: float
                 ) -> int | None:
    """A serialized ``ewb/motor_voltage`` sample to the plant's core at ``now_s``: the stamp it
    answers when it came from the bound controller (an answer a lockstep pacer counts), else
    None."""
    try:
        t_ns, source, volts, flag, _ = cdr.decode_vector3(data)
    except ValueError as exc:
        core.malformed(str(exc), now_s)
        return None
    if core.on_command(t_ns, source, info.get('publication_sequence_number'), volts,
                       ifc.is_decline(flag), now_s):
        return int(t_ns)
    return None


def plant_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(PacerConfig), *specs_of(PlantConfig),
            *specs_of(DriverConfig), *effect_specs()]


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_plant')
        self.params, self.status, common = node_parts(
            self, plant_specs(), self._ok_message, self._values, self._validate, self._apply)
        self._plant_params = plant_params(self.params.values)
        cfg: PlantConfig = self.params.config(PlantConfig)
        pace: PacerConfig = self.params.config(PacerConfig)
        ns, me = self.get_namespace(), self.get_fully_qualified_name()
        clock = {'global': ifc.CLOCK, 'corner': ifc.CORNER_CLOCK, 'none': None}[cfg.clock]
        self.pacer = make_pacer(self, self.status, pace, common, ('command',), clock)
        self.core = PlantCore(
            self._plant_params, self.params.config(DriverConfig), parse_mu_profile(cfg.pad_mu),
            cfg.screw_efficiency, pace.period_s, self.status,
            resolve_name(cfg.command_source, ns), for_corner(parse_faults(cfg.faults),
                                                             ns.strip('/')),
            cfg.fault_seed, cfg.clock_period_s)
        self.cfg, self.identity, self.started, self.finished_run = cfg, me, False, False
        self.steps_total = int(round(cfg.duration_s / pace.period_s))
        self.round_trips, self.published_at, self.t_run = RoundTrips(), 0.0, 0.0
        q = self.pacer.control_qos
        self.writers = PlantWriters(self.status, me, q, self.core.sim.has_supply_model)
        self.sub_voltage = self.pacer.subscribe(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE, q,
                                                self.on_voltage)
        self.create_service(Trigger, ifc.START_SERVICE, self._on_start)
        self.create_service(Trigger, ifc.CLEAR_FAILSAFE_SERVICE, self._on_clear_failsafe)
        effects = ', '.join(self._plant_params.effects_on) or 'none (the paper)'
        self.get_logger().info(f'EWB plant: {pace.mode}, {pace.rate_hz:g} Hz, mu_p='
                               f'{cfg.pad_mu}, eta_p={cfg.screw_efficiency}, commands from '
                               f'{self.core.gate.expected or "any"}, actuator effects: {effects}')

    # -- parameters -----------------------------------------------------------------------------
    def _validate(self, v: dict[str, Any]) -> None:
        check_plant_values(plant_params(v), v)

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        # Attribute assignment is atomic: the loop thread sees the old or the new value.
        if 'pad_mu' in changed:
            self.core.sim.pad_mu_profile = parse_mu_profile(changed['pad_mu'])
        if 'screw_efficiency' in changed:
            self.core.sim.screw_efficiency = float(changed['screw_efficiency'])
        self.pacer.apply_parameters(changed)

    # -- diagnostics ----------------------------------------------------------------------------
    def _ok_message(self) -> str:
        return 'finished' if self.finished_run else 'running' if self.started else \
            'waiting for start'

    def _values(self) -> dict[str, Any]:
        core = self.core
        out: dict[str, Any] = {**core.counts, **self.pacer.values(), 'sim_time_s': core.t_s,
                               'clamp_force_N': core.sim.clamp_force_N,
                               'pad_mu': core.sim.pad_mu_profile(core.t_s),
                               'driver': core.driver.mode.value,
                               'command_source': core.gate.bound or '',
                               'run_wall_s': round(time.monotonic() - self.t_run
                                                   if self.started else 0.0, 6)}
        return {**out, **self.round_trips.values()}

    def _on_start(self, request: Any, response: Any) -> Any:
        self.started = True
        response.success, response.message = True, 'started'
        return response

    def _on_clear_failsafe(self, request: Any, response: Any) -> Any:
        response.success = self.core.driver.clear_latch()
        response.message = ('latch cleared: the driver returns to normal once commands flow'
                            if response.success else 'no latched fail-safe')
        return response

    # -- commands -------------------------------------------------------------------------------
    def connected(self) -> bool:
        """An encoder reader and a voltage writer are there."""
        return self.writers.encoder.get_subscription_count() > 0 \
            and self.sub_voltage.get_publisher_count() > 0

    def on_voltage(self, data: bytes, info: dict[str, Any]) -> None:
        t_ns = take_command(self.core, data, info, self.pacer.time.now())
        if t_ns is not None:
            if t_ns == self.core.last_sample_ns:
                self.round_trips.add(time.monotonic() - self.published_at)
            self.pacer.answered(t_ns)

    # -- the pacer's source ---------------------------------------------------------------------
    def publish_period(self, t_ns: int, wire_ns: int) -> Iterable[int]:
        out = self.core.outputs(wire_ns)
        stamps = self.writers.publish_encoder(out)
        self.published_at = time.monotonic()
        self.writers.publish_truth(out, wire_ns)
        if out.clock_ns is not None:
            self.pacer.publish_clock(out.clock_ns)
        return stamps

    def step(self, now_s: float) -> None:
        self.core.step(now_s)

    def finished(self) -> bool:
        return self.steps_total > 0 and self.core.k >= self.steps_total

    # -- the run --------------------------------------------------------------------------------
    def run(self) -> None:
        failed = True
        try:
            if wait_for_start(self):
                self.get_logger().info('simulation started')
                self.t_run = time.monotonic()
                self.pacer.run_source(self)
                self.finished_run = self.finished()
            failed = False
        finally:
            self.writers.end_of_run(self.core)
            if self.finished_run:
                self.status.info(f'finished after {self.core.k} steps')
            self.status.finish('finished' if self.finished_run else 'stopped', failed)

    def keep_running(self) -> bool:
        """After the run: stay up only when told to (late readers), else the process ends."""
        return self.cfg.linger or not self.finished_run


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(PlantNode, args)


if __name__ == '__main__':
    main()
