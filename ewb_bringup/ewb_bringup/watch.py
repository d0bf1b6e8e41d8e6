"""The launcher's own ROS side: /diagnostics of every node, the plants' start services, graph.

It takes /diagnostics only (a few messages per second); the control topics are recorded by the
recorder node, not collected here - this process stays off the two cores the loop runs on.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import rclpy
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from ewb_msgs_py import interface as ifc
from ewb_runtime.node import resolve_name
from ewb_runtime.take_loop import TakeLoop

__all__ = ['Status', 'GraphWatch']


class Status:
    """The last status of one node (level, message, values)."""

    def __init__(self, level: int, message: str, values: dict[str, str], seen_s: float) -> None:
        self.level, self.message, self.values, self.seen_s = level, message, values, seen_s


class GraphWatch:
    def __init__(self) -> None:
        self.node: Node = rclpy.create_node('ewb_bringup')
        self.loop = TakeLoop(self.node)
        self.loop.subscribe(ifc.DiagnosticArray, ifc.DIAGNOSTICS, ifc.DIAGNOSTICS_QOS,
                            self.on_diagnostics)
        self.latest: dict[str, Status] = {}
        self.errors: list[tuple[float, str, str]] = []      # (time, node, message)
        self._clients: dict[str, Any] = {}

    def on_diagnostics(self, data: bytes, info: dict[str, Any]) -> None:
        arr = deserialize_message(data, ifc.DiagnosticArray)
        now = time.monotonic()
        for st in arr.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            self.latest[st.name] = Status(level, st.message,
                                          {kv.key: kv.value for kv in st.values}, now)
            if level >= 2:
                self.errors.append((now, st.name, st.message))

    def watch_first(self, msg_type: Any, topic: str) -> Callable[[], bool]:
        """Whether a sample has come on ``topic`` (transient-local: one published before this
        reader matched counts too); the reader is dropped as soon as it has (the launcher stays
        off the control topics)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        got: list[int] = []
        sub = self.loop.subscribe(msg_type, topic, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL), lambda data, info: got.append(1))
        live = [True]

        def seen() -> bool:
            if got and live[0]:
                live[0] = False
                self.loop.unsubscribe(sub)
            return bool(got)
        return seen

    def poll(self, timeout_s: float) -> None:
        self.loop.spin_once(timeout_s)

    def subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def publishers(self, topic: str) -> int:
        return self.node.count_publishers(topic)

    def subscriber_nodes(self, topic: str) -> set[str]:
        """Fully qualified names of the nodes with a reader on ``topic``."""
        return {resolve_name(i.node_name, i.node_namespace)
                for i in self.node.get_subscriptions_info_by_topic(topic)}

    def publisher_nodes(self, topic: str) -> set[str]:
        return {resolve_name(i.node_name, i.node_namespace)
                for i in self.node.get_publishers_info_by_topic(topic)}

    def node_names(self) -> set[str]:
        out = set()
        for name, ns in self.node.get_node_names_and_namespaces():
            out.add(f'{ns.rstrip("/")}/{name}')
        return out

    def _call(self, kind: Any, service: str, request: Any, timeout_s: float) -> Any:
        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self.node.create_client(kind, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise RuntimeError(f'{service} did not appear')
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        # The diagnostics subscription is served by the take loop, not by this spin.
        while not future.done() and time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.01)
        if not future.done():
            raise RuntimeError(f'{service} did not answer within {timeout_s:g} s')
        return future.result()

    def trigger(self, fqn: str, service: str, timeout_s: float = 10.0) -> str:
        """Call ``<fqn>/<service>`` (std_srvs/Trigger); its message (RuntimeError if it
        refuses)."""
        result = self._call(Trigger, f'{fqn}/{service}', Trigger.Request(), timeout_s)
        if not result.success:
            raise RuntimeError(f'{fqn}/{service}: {result.message}')
        return str(result.message)

    def start(self, plant_fqn: str, timeout_s: float = 10.0) -> None:
        """Call the plant's ~/start service."""
        self.trigger(plant_fqn, 'start', timeout_s)

    def set_parameters(self, fqn: str, values: dict[str, Any], timeout_s: float = 10.0) -> None:
        """Set parameters of node ``fqn`` and wait for its answer (RuntimeError naming a
        refusal)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg()
                              for k, v in values.items()]
        result = self._call(SetParameters, f'{fqn}/set_parameters', request, timeout_s)
        for name, r in zip(values, result.results):
            if not r.successful:
                raise RuntimeError(f'{fqn}: {name} refused: {r.reason}')

    def close(self) -> None:
        self.node.destroy_node()
