"""Demand player (``ewb-demand``; ``ros2 run ewb_controller demand``).

Publishes a clamp-force demand profile so a scenario needs no hand-typed messages. In lockstep
mode it publishes the profile on a grid of ``rate_hz`` (set it to the control rate), each sample
stamped with its time, staying ``lookahead_s`` ahead of ``/clock``: the controller answers a
sample once it holds the demand for that time, which makes the run deterministic, and the
lookahead keeps the player off the loop's critical path. In realtime mode it publishes at
``rate_hz`` stamped with the current time.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.clock import Clock as NodeClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ewb_controller.demand_profiles import parse_demand_profile
from ewb_msgs_py import interface as ifc
from ewb_msgs_py.runtime import (OK, ParamSpec, TakeLoop, declare_parameters,
                                 diagnostic_array, run_node_process, running)

PARAMS = (
    ParamSpec('profile', 'step:30000', 'step:F[,T_S] | modified:F[,RISE_S] | sine:MEAN,AMP,HZ '
              '| csv:PATH (columns t,clamp_force_N); changeable at runtime.',
              number_or_string=True),
    ParamSpec('mode', 'lockstep', 'lockstep (follows /clock) or realtime.', read_only=True,
              choices=('lockstep', 'realtime')),
    ParamSpec('rate_hz', 1000.0, 'Sample rate of the published profile, Hz (lockstep: the '
              'control rate).', read_only=True, range=(0.1, 100000.0)),
    ParamSpec('lookahead_s', 0.02, 'Lockstep: how far ahead of /clock samples are published.',
              read_only=True, range=(0.0, 10.0)),
)


class DemandNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_demand')
        self.values = declare_parameters(self, PARAMS, self._validate, self._apply)
        self.profile = parse_demand_profile(self.values['profile'])
        self.mode = self.values['mode']
        self.published = 0
        self.io = rclpy.create_node('ewb_demand_io', context=self.context,
                                    start_parameter_services=False)
        self.pub = self.io.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                            ifc.LATCHED_QOS)
        self.sub_clock = self.io.create_subscription(Clock, ifc.CLOCK, lambda _: None,
                                                     ifc.CONTROL_QOS)
        self.loop = TakeLoop(self.io, [self.sub_clock])
        self.pub_diag = self.create_publisher(ifc.DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        # Wall-clock (steady) timer: diagnostics must flow even while sim time stands still.
        self.create_timer(1.0, self.publish_diagnostics,
                          clock=NodeClock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'EWB demand: {self.values["profile"]}, {self.mode}')

    def _validate(self, v: dict) -> None:
        parse_demand_profile(v['profile'])

    def _apply(self, values: dict, changed: dict) -> None:
        if 'profile' in changed:
            self.profile = parse_demand_profile(changed['profile'])
        self.values.update(changed)

    def publish_diagnostics(self) -> None:
        self.pub_diag.publish(diagnostic_array(
            self.get_clock().now().to_msg(), 'ewb_demand', 'ewb_corner_module', OK, 'publishing',
            {'profile': self.values['profile'], 'published': self.published}))

    def publish(self, t_ns: int, t_s: float) -> None:
        self.pub.publish(ifc.wrench_msg(t_ns, self.profile(t_s)))
        self.published += 1

    def run(self) -> None:
        if self.mode == 'lockstep':
            period_ns = int(round(1e9 / self.values['rate_hz']))
            ahead_ns = int(round(self.values['lookahead_s'] * 1e9))
            j = 0
            while running():
                try:
                    taken = self.loop.take(0.1)
                except Exception:  # noqa: BLE001 - context shut down while waiting
                    if running():
                        raise
                    return
                if not taken:
                    continue
                now_ns = max(ifc.stamp_to_ns(msg.clock) for _, msg in taken)
                while j * period_ns <= now_ns + ahead_ns:
                    self.publish(j * period_ns, j * period_ns * 1e-9)
                    j += 1
            return
        period = 1.0 / self.values['rate_hz']
        t0 = time.monotonic()
        k = 0
        while running():
            self.publish(self.get_clock().now().nanoseconds, time.monotonic() - t0)
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))


def main(args=None) -> None:
    run_node_process(DemandNode, args)


if __name__ == '__main__':
    main()
