"""Configuration every node shares, and how a configuration field becomes a parameter.

Plain Python (no rclpy): the physics, the laws and the offline runner build the same
dataclasses the nodes declare their parameters from (:mod:`ewb_runtime.parameters`), so a
scenario is written once. A field is a parameter when its metadata carries a ``doc``
(:func:`param` spells it: description, range or choices, whether it may change at runtime).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from ewb_msgs_py.names import MODES
from ewb_runtime.timebase import STAMP_TOLERANCE_S, STAMP_WINDOW_S

__all__ = ['param', 'CommonConfig', 'resolve_name', 'config_from_values', 'PacerConfig', 'ALL',
           'holds_ns', 'default_of']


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


#: ``lockstep_awaits`` default: everything the node has.
ALL = '*'


@dataclasses.dataclass(frozen=True)
class PacerConfig:
    mode: str = dataclasses.field(default='lockstep', metadata=param(
        'lockstep (deterministic, simulated time) or realtime (wall clock).',
        choices=MODES))
    rate_hz: float = dataclasses.field(default=1000.0, metadata=param(
        'The control rate: one period of work per 1/rate_hz, Hz.', range=(1.0, 100000.0)))
    lockstep_timeout_s: float = dataclasses.field(default=2.0, metadata=param(
        'Lockstep: wall time to wait for what a period awaits before going on without it, s.',
        range=(0.001, 3600.0)))
    lockstep_awaits: str = dataclasses.field(default=ALL, metadata=param(
        "Lockstep: comma-separated inputs a period waits for ('*': all the node has; a "
        'harness removes a peer it killed).', runtime=True))
    lockstep_holds_s: str = dataclasses.field(default='', metadata=param(
        'Lockstep: comma-separated simulated times at which the node holds before that '
        "period's work until ~/resume is called (fault injection at an exact instant).",
        runtime=True))
    stamp_tolerance_s: float = dataclasses.field(default=STAMP_TOLERANCE_S, metadata=param(
        "Realtime: how far a stamp may lead this node's clock (clock offset between hosts), "
        's.', range=(0.0, 10.0)))
    stamp_window_s: float = dataclasses.field(default=STAMP_WINDOW_S, metadata=param(
        'Realtime: a sample stamped further in the past than this is refused, s.',
        range=(0.001, 3600.0)))

    def __post_init__(self) -> None:
        holds_ns(self.lockstep_holds_s)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def holds_ns(text: str) -> list[int]:
    """``lockstep_holds_s`` as sorted nanoseconds (ValueError naming a bad entry)."""
    out = []
    for item in text.split(','):
        if not item.strip():
            continue
        try:
            t = float(item)
        except ValueError:
            raise ValueError(f'lockstep_holds_s={text!r}: {item!r} is not a time') from None
        if not (math.isfinite(t) and t >= 0.0):
            raise ValueError(f'lockstep_holds_s={text!r}: {item!r} must be >= 0 s')
        out.append(int(round(t * 1e9)))
    return sorted(out)


def default_of(cls: Any, name: str) -> Any:
    """The default of field ``name`` of the dataclass ``cls``: a node's configuration is where
    a scenario's defaults are written once (the offline tools take them from there)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is dataclasses.MISSING:
                raise KeyError(f'{cls.__name__}.{name} has no default')
            return f.default
    raise KeyError(f'{cls.__name__} has no field {name!r}')
