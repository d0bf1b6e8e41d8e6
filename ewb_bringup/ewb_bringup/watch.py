"""The launcher's own ROS side: /diagnostics of every node, the plants' start services, graph.

It takes /diagnostics only (a few messages per second); the control topics are recorded by the
recorder node, not collected here - this process stays off the two cores the loop runs on.
"""

from __future__ import annotations

import time
from typing import Any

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

    def start(self, plant_fqn: str, timeout_s: float = 10.0) -> None:
        """Call the plant's ~/start service (std_srvs/Trigger)."""
        client = self._clients.get(plant_fqn)
        if client is None:
            client = self._clients[plant_fqn] = self.node.create_client(
                Trigger, f'{plant_fqn}/start')
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise RuntimeError(f'{plant_fqn}/start did not appear')
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout_s
        # The diagnostics subscription is served by the take loop, not by this spin.
        while not future.done() and time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.01)
        if not future.done() or not future.result().success:
            raise RuntimeError(f'{plant_fqn} did not start')

    def close(self) -> None:
        self.node.destroy_node()
