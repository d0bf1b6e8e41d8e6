"""ABS node (``ewb-abs``; ``ros2 run ewb_vehicle abs``): the brake-force distribution and the
anti-lock law on the wheel-speed sensors' readings, one demand per corner.

It reads ``/vehicle/wheel_speed`` (the sensors' readings, from the vehicle node) and nothing
else - no ground truth. Each reading of t_k is answered, in order (a lockstep responder of its
pacer; in realtime the newest), with the law's step :meth:`ewb_vehicle.abs.AbsLaw.update` at
t_k with the pedal's demand of t_k: every corner's ``ewb/clamp_force_demand`` stamped t_k+1,
the time it applies from - a controller that waits for "a demand stamped at or after its
encoder sample" then answers t_k+1 with exactly the demand :func:`ewb_vehicle.run.simulate_stop`
gives it; the first reading is preceded by the pedal-only demand stamped t_0. Then what the law
saw: ``vehicle/abs`` per corner (the estimated slip, the phase) and ``/vehicle/abs_reference``
(the speed and deceleration estimates, the pedal), stamped t_k.

The law, its model of the brake and the pedal come from the stop's options (the parameters of
``ewb-sim vehicle``'s options, read as ``ewb-sim vehicle`` reads them).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

from rclpy.node import Node

from ewb_controller.demand_profiles import parse_demand_profile
from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.config import CommonConfig
from ewb_runtime.guards import SourceGate
from ewb_runtime.node import node_parts
from ewb_runtime.pacer import make_pacer
from ewb_runtime.parameters import ParamSpec, specs_of
from ewb_runtime.status import Level
from ewb_vehicle.abs import WheelSpeeds
from ewb_vehicle.params import CORNERS
from ewb_vehicle.run import PHASE_CODE
from ewb_vehicle.vehicle_node import option_specs, pacer_specs, read_spec

__all__ = ['AbsNode', 'WheelSample', 'main', 'abs_specs', 'VEHICLE_NAME']

#: The writer of the wheel speeds the law reads.
VEHICLE_NAME = '/ewb_vehicle'


def abs_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *pacer_specs(), *option_specs()]


@dataclasses.dataclass(frozen=True)
class WheelSample:
    """The four wheel-speed readings of one period, waiting to be answered."""

    stamp_ns: int
    wheel_speed_rad_s: tuple[float, float, float, float]
    end_of_run: bool = False
    #: A refused reading never reaches the inbox, so every sample in it marks time.
    timed: bool = True


class AbsNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_abs')
        self.params, self.status, common = node_parts(
            self, abs_specs(), self._ok_message, self._values, self._validate, self._apply)
        spec, pace = read_spec(self.params.values)
        self.pacer = make_pacer(self, self.status, pace, common, ())
        self.law = spec.law(spec.vehicle())
        self.pedal = parse_demand_profile(spec.pedal)
        self.period_ns = int(round(spec.period_s * 1e9))
        me = self.get_fully_qualified_name()
        q, dq, pub = self.pacer.control_qos, self.pacer.demand_qos, self.status.publisher
        self.pub_demand = [pub(ifc.WrenchStamped, ifc.topic_in(c, ifc.CLAMP_FORCE_DEMAND), dq)
                           for c in CORNERS]
        self.pub_state = [pub(ifc.Vector3Stamped, ifc.topic_in(c, ifc.ABS_STATE), q)
                          for c in CORNERS]
        self.pub_reference = pub(ifc.Vector3Stamped, ifc.ABS_REFERENCE, q)
        self.encode_demand = cdr.WrenchWriter(me)
        self.encode_vector = cdr.Vector3Writer(me)
        self.gate = SourceGate(VEHICLE_NAME, 'wheel_speed')
        self.inbox: list[WheelSample] = []
        self.pacer.subscribe(ifc.JointState, ifc.WHEEL_SPEED, q, self.on_wheel_speed)
        self.answered, self.refused = 0, 0
        self.last: Any = None
        self.get_logger().info(f'EWB ABS: {self.law.name}, pedal {spec.pedal}, {pace.mode}')

    def _validate(self, values: dict[str, Any]) -> None:
        read_spec(values)

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        self.pacer.apply_parameters(changed)

    def _ok_message(self) -> str:
        return 'braking' if self.answered else 'waiting for the wheel speeds'

    def _values(self) -> dict[str, Any]:
        out = self.last
        return {**self.pacer.values(), 'answered': self.answered,
                'refused_wheel_speed': self.refused, 'law': self.law.name,
                'vehicle_speed_hat_m_s': out.vehicle_speed_hat_m_s if out else math.nan,
                **({f'phase_{c}': ph.value for c, ph in zip(CORNERS, out.phase)} if out else {})}

    # -- the input ------------------------------------------------------------------------------
    def on_wheel_speed(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, _, _, velocity, _ = cdr.decode_joint_state(data)
        except ValueError as exc:
            self._refuse(f'refused a malformed wheel-speed sample: {exc}')
            return
        why = self.gate.admit(source, info.get('publication_sequence_number'))
        if why is None and not (len(velocity) == 4 and all(map(math.isfinite, velocity))):
            why = f'refused wheel speeds {velocity!r}: need four finite readings'
        if why is not None:
            self._refuse(why)
            return
        self.inbox.append(WheelSample(t_ns, (velocity[0], velocity[1], velocity[2],
                                             velocity[3])))

    def _refuse(self, message: str) -> None:
        self.refused += 1
        self.status.event('wheel_speed', Level.WARN, message, at_s=self.pacer.time.now())

    # -- what a responder's pacer asks ----------------------------------------------------------
    def missing(self, stamp_ns: int) -> list[str]:
        return []

    def tick(self) -> None:
        pass

    def next_deadline_s(self) -> float | None:
        return None

    # -- answers --------------------------------------------------------------------------------
    def _publish_demands(self, stamp_ns: int, demands: tuple[float, ...]) -> None:
        for pub, value in zip(self.pub_demand, demands):
            pub.publish(self.encode_demand(stamp_ns, value))

    def process(self, item: WheelSample, advance: Callable[[int], None]) -> None:
        t_s = self.pacer.time.law_time(item.stamp_ns)
        if not self.answered:
            self._publish_demands(item.stamp_ns, tuple(self.law.pedal_only(self.pedal(t_s))))
        pedal = float(self.pedal(t_s))
        out = self.law.update(t_s, WheelSpeeds(item.wheel_speed_rad_s), pedal)
        self._publish_demands(item.stamp_ns + self.period_ns, out.clamp_force_demand_N)
        for pub, slip, phase in zip(self.pub_state, out.slip_hat, out.phase):
            pub.publish(self.encode_vector(item.stamp_ns, slip, float(PHASE_CODE[phase])))
        self.pub_reference.publish(self.encode_vector(
            item.stamp_ns, out.vehicle_speed_hat_m_s, out.deceleration_hat_m_s2, pedal))
        self.answered += 1
        self.last = out

    def run(self) -> None:
        failed = True
        try:
            self.pacer.run_responder(self, self.inbox, self.process, clock=False)
            failed = False
        finally:
            self.status.finish('stopped', failed)


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(AbsNode, args)


if __name__ == '__main__':
    main()
