"""Clock authority for several corners in lockstep (``ewb-clock``; ``ros2 run ewb_bringup
clock``).

Each corner's plant publishes its simulated time on ``<corner>/ewb/clock``; this node publishes
``/clock`` as the smallest of them, so the graph's one time base advances only when every corner
has got there. The corners stay independent (each plant advances when its own controller has
answered, so each corner's run equals its own offline run); what the shared time gates is what
every sim-time node reads, the demand players among them.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

from rclpy.node import Node

from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.config import CommonConfig, param
from ewb_runtime.node import node_parts
from ewb_runtime.parameters import ParamSpec, config_from_values, specs_of
from ewb_runtime.process import running
from ewb_runtime.take_loop import TakeLoop

__all__ = ['ClockConfig', 'ClockNode', 'main', 'clock_specs']


@dataclasses.dataclass(frozen=True)
class ClockConfig:
    corners: str = dataclasses.field(default=','.join(ifc.CORNERS), metadata=param(
        'Comma-separated corner namespaces whose ewb/clock are combined.'))

    def __post_init__(self) -> None:
        if not [c for c in self.corners.split(',') if c.strip()]:
            raise ValueError(f'corners={self.corners!r}: name at least one corner')


def clock_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(ClockConfig)]


class ClockNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_clock')
        self.params, self.status, _ = node_parts(
            self, clock_specs(), self._ok_message, self._values,
            lambda v: config_from_values(ClockConfig, v))
        cfg: ClockConfig = self.params.config(ClockConfig)
        self.corners = [c.strip() for c in cfg.corners.split(',') if c.strip()]
        self.times: dict[str, int] = {}
        self.published_ns = -1
        self.published = 0
        self.loop = TakeLoop(self)
        self.pub = self.status.publisher(ifc.Clock, ifc.CLOCK, ifc.CLOCK_PUBLISH_QOS)
        for c in self.corners:
            self.loop.subscribe(ifc.Clock, ifc.topic_in(c, ifc.CORNER_CLOCK), ifc.CLOCK_QOS,
                                self._handler(c))

    def _handler(self, corner: str) -> Callable[[bytes, dict[str, Any]], None]:
        def on_clock(data: bytes, info: dict[str, Any]) -> None:
            try:
                self.times[corner] = max(self.times.get(corner, -1), cdr.decode_clock(data))
            except ValueError:
                pass
        return on_clock

    def _ok_message(self) -> str:
        return f'/clock at {max(self.published_ns, 0) * 1e-9:.3f} s'

    def _values(self) -> dict[str, Any]:
        return {'published': self.published,
                **{f'{c}_s': self.times.get(c, -1) * 1e-9 for c in self.corners}}

    def run(self) -> None:
        failed = True
        try:
            last = time.monotonic()
            while running():
                self.loop.spin_once(0.05)
                if len(self.times) < len(self.corners):
                    continue
                now_ns = min(self.times.values())
                # Say it again now and then: /clock readers are best effort.
                if now_ns > self.published_ns or time.monotonic() - last > 0.05:
                    self.pub.publish(cdr.encode_clock(now_ns))
                    self.published_ns = now_ns
                    self.published += 1
                    last = time.monotonic()
            failed = False
        finally:
            self.status.finish('stopped', failed)


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(ClockNode, args)


if __name__ == '__main__':
    main()
