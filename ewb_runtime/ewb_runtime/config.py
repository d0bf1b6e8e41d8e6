"""Configuration every node shares, and how a configuration field becomes a parameter.

Plain Python (no rclpy): the physics, the laws and the offline runner build the same
dataclasses the nodes declare their parameters from (:mod:`ewb_runtime.parameters`), so a
scenario is written once. A field is a parameter when its metadata carries a ``doc``
(:func:`param` spells it: description, range or choices, whether it may change at runtime).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

__all__ = ['param', 'CommonConfig', 'resolve_name', 'config_from_values']


def param(doc: str, *, range: tuple[float, float] | None = None,
          choices: tuple[str, ...] | None = None, runtime: bool = False,
          number_or_string: bool = False) -> dict[str, Any]:
    """Metadata of a configuration field that is also a ROS parameter."""
    return {'doc': doc, 'range': range, 'choices': choices, 'runtime': runtime,
            'number_or_string': number_or_string}


@dataclasses.dataclass(frozen=True)
class CommonConfig:
    corner_id: str = dataclasses.field(default='', metadata=param(
        "hardware_id of this node's diagnostics; empty: the namespace, or ewb_corner_module "
        'without one.'))
    realtime_priority: int = dataclasses.field(default=0, metadata=param(
        'SCHED_FIFO priority of the loop thread (its middleware threads one below); 0: normal '
        'scheduling. Needs root or CAP_SYS_NICE.', range=(0, 98)))
    cpu_latency_us: int = dataclasses.field(default=-1, metadata=param(
        'The CPU wake-up latency asked of the kernel while the loop runs (PM QoS, '
        '/dev/cpu_dma_latency), us; 0 keeps idle CPUs polling instead of halting; -1: no '
        'request. Needs root.', range=(-1, 1_000_000)))
    status_clear_s: float = dataclasses.field(default=2.0, metadata=param(
        'A WARN/ERROR clears this long after its cause is gone, s.', range=(0.0, 3600.0)))


def resolve_name(name: str, namespace: str) -> str:
    """A node name as a fully qualified one: relative names resolve in ``namespace``."""
    if not name or name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


def config_from_values(cls: type, values: Mapping[str, Any], **extra: Any) -> Any:
    """Build ``cls`` from parameter values (fields without a parameter keep their default)."""
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {k: v for k, v in values.items() if k in names}
    kwargs.update(extra)
    return cls(**kwargs)
