"""Demand player (``ewb-demand``; ``ros2 run ewb_controller demand``).

Publishes a clamp-force demand profile so a scenario needs no hand-typed messages: the samples
of :class:`ewb_controller.player.DemandPlayer` (the profile through the player's own fault
port) on its pacer's grid. Lockstep: each sample stamped with its time, ``lookahead_s`` ahead of
``/clock`` (read best effort, so any clock source drives it); a jump ahead of more than
``max_catch_up_s`` skips to the new time, a jump back plays on from there, both reported.
Realtime: every period, stamped with the wall clock, never in a burst (periods not sent on time
are counted, ``late_samples``).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from ewb_controller.config import DemandConfig, check_burst
from ewb_controller.demand_profiles import parse_demand_profile
from ewb_controller.player import DemandPlayer
from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.config import CommonConfig
from ewb_runtime.faults import for_corner, parse_faults
from ewb_runtime.pacer import PacerConfig, make_pacer
from ewb_runtime.node import node_parts
from ewb_runtime.parameters import ParamSpec, config_from_values, specs_of
from ewb_runtime.status import Level

__all__ = ['DemandNode', 'main', 'demand_specs', 'check_burst']


def demand_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(PacerConfig), *specs_of(DemandConfig)]


class DemandNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_demand')
        self.params, self.status, common = node_parts(
            self, demand_specs(), self._ok_message, self._values, self._validate, self._apply)
        self.cfg: DemandConfig = self.params.config(DemandConfig)
        pace: PacerConfig = self.params.config(PacerConfig)
        ns = self.get_namespace()
        self.pacer = make_pacer(self, self.status, pace, common, ('clock',))
        self.player = DemandPlayer(parse_demand_profile(self.cfg.profile), pace.period_s,
                                   for_corner(parse_faults(self.cfg.faults), ns.strip('/')),
                                   self.cfg.fault_seed)
        self.encode = cdr.WrenchWriter(self.get_fully_qualified_name())
        self.pub = self.status.publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                         self.pacer.demand_qos)
        self.published = 0
        self.get_logger().info(f'EWB demand: {self.cfg.profile}, {pace.mode}')

    def _validate(self, v: dict[str, Any]) -> None:
        check_burst(config_from_values(PacerConfig, v), config_from_values(DemandConfig, v))
        parse_demand_profile(v['profile'])
        parse_faults(v['faults'])

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        if 'profile' in changed:
            self.player.profile = parse_demand_profile(changed['profile'])
        self.pacer.apply_parameters(changed)

    def _ok_message(self) -> str:
        return 'publishing'

    def _values(self) -> dict[str, Any]:
        return {'published': self.published, **self.player.counts, **self.pacer.values(),
                **self.status.counts,
                'profile': self.params['profile']}

    def publish_period(self, t_ns: int, wire_ns: int) -> None:
        for stamp, value in self.player.samples(t_ns, wire_ns):
            self.pub.publish(self.encode(stamp, value))
            self.published += 1

    def _on_jump(self, direction: str, skipped: int) -> None:
        self.player.counts['clock_jumps'] += 1
        if direction == 'back':
            self.status.event('clock', Level.WARN, '/clock went back: playing on from there')
        else:
            self.status.count('skipped_samples', skipped)
            self.status.event('clock', Level.WARN, f'/clock jumped ahead: skipped {skipped} '
                              f'samples (more than {self.cfg.max_catch_up_s:g} s)')

    def run(self) -> None:
        failed = True
        try:
            self.pacer.run_follower(self, self.cfg.lookahead_s, self.cfg.max_catch_up_s,
                                    self._on_jump,
                                    ifc.CLOCK_RELIABLE_QOS if self.cfg.clock_reliable else None)
            failed = False
        finally:
            self.status.finish('stopped', failed)


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(DemandNode, args)


if __name__ == '__main__':
    main()
