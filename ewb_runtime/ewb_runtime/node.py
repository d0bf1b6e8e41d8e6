"""The parts every EWB node is built of, wired in one call (composition, not a base class).

A node is an rclpy ``Node`` that holds its parts: a :class:`~ewb_runtime.parameters.
ParameterBinding` (its configuration dataclasses as parameters), a :class:`~ewb_runtime.
reporter.StatusReporter` (its one status on /diagnostics) and, for the loops, a pacer
(:mod:`ewb_runtime.pacer`); the recorder and the live view use a take loop of their own.
:func:`node_parts` builds the first two the same way for every node.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

from rclpy.node import Node

from ewb_runtime.config import CommonConfig, resolve_name
from ewb_runtime.parameters import ParameterBinding, ParamSpec
from ewb_runtime.realtime import hold_cpu_latency, quiet_gc, request_realtime_priority
from ewb_runtime.reporter import READERS_PREFIX, WRITERS_PREFIX, StatusReporter
from ewb_runtime.status import Level

__all__ = ['node_parts', 'enter_loop', 'CommonConfig', 'Level', 'resolve_name',
           'READERS_PREFIX', 'WRITERS_PREFIX', 'GRAPH_CHECK_NOTE']

#: Why the realtime nodes never query the graph: rclpy holds the GIL through
#: get_publishers_info_by_topic, which waits on DDS discovery - measured here, a node joining
#: the graph stalled a realtime plant 174 ms and its controller 333 ms. A second writer is found
#: by its samples instead (source tag and publication sequence, ewb_runtime.guards.SourceGate).
GRAPH_CHECK_NOTE = 'graph queries hold the GIL during discovery'


def node_parts(node: Node, specs: Iterable[ParamSpec], ok_message: Callable[[], str],
               values: Callable[[], dict[str, Any]],
               validate: Callable[[dict[str, Any]], None] | None = None,
               apply: Callable[[dict[str, Any], dict[str, Any]], None] | None = None
               ) -> tuple[ParameterBinding, StatusReporter, CommonConfig]:
    """The node's parameters (``specs``, which include :class:`CommonConfig`'s) and its status
    reporter; ``hardware_id`` is ``corner_id``, else the namespace."""
    params = ParameterBinding(node, specs, validate, apply)
    common: CommonConfig = params.config(CommonConfig)
    hardware = common.corner_id or node.get_namespace().strip('/') or 'ewb_corner_module'
    status = StatusReporter(node, hardware, common.status_clear_s, ok_message, values)
    return params, status, common


def enter_loop(node: Node, common: CommonConfig, realtime: bool) -> None:
    """For a loop thread once start-up is done: SCHED_FIFO at ``realtime_priority`` (when
    ``realtime``), the CPU latency request of ``cpu_latency_us`` and the quiet collector."""
    logger = node.get_logger()
    if realtime:
        request_realtime_priority(logger, common.realtime_priority)
    hold_cpu_latency(logger, common.cpu_latency_us)
    quiet_gc()
