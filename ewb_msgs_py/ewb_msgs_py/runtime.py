"""Node plumbing shared by the EWB nodes: a low-overhead take loop, diagnostics, parameters.

Why a take loop: rclpy's default executor rebuilds its wait set for every callback. Measured
here, a two-process ping-pong with executors on both sides reached ~2000 round trips/s (p50
0.49 ms, p99 0.90 ms); waiting on just the hot subscriptions and taking directly reached ~7600/s
(p50 0.09 ms, p99 0.53 ms) - the difference between a 1 kHz loop with headroom and one without.
(rclpy.experimental.EventsExecutor delivered no messages in the same test and spun a core.) The hot
subscriptions therefore live on a second, executor-free node driven by one thread; parameters,
services and timers stay on the main node under an ordinary executor.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

__all__ = ['TakeLoop', 'diagnostic_array', 'ParamSpec', 'declare_parameters', 'spin_nodes',
           'OK', 'WARN', 'ERROR', 'running', 'run_node_process', 'request_realtime_priority']

#: Set by SIGINT/SIGTERM in a node process; every loop checks it through :func:`running`.
STOP = threading.Event()

#: A launcher that sets this to its own pid gets the node stopped (SIGTERM) when it dies.
PARENT_PID_ENV = 'EWB_PARENT_PID'

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


class TakeLoop:
    """Wait on a fixed set of subscriptions and take their messages in the calling thread.

    The subscriptions must belong to a node that is never added to an executor (otherwise the
    executor would take the same messages).
    """

    def __init__(self, node: Node, subscriptions: Sequence[Subscription],
                 raw: bool = False) -> None:
        self._subs = list(subscriptions)
        self._raw = raw      # serialized CDR bytes instead of messages (recorders)
        self._context = node.context
        self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self._context.handle)

    def add(self, subscription: Subscription) -> int:
        """Wait on one more subscription from the next :meth:`take` on; returns its index."""
        self._subs.append(subscription)
        self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self._context.handle)
        return len(self._subs) - 1

    def take(self, timeout_s: float) -> list[tuple[int, Any]]:
        """Messages ready within ``timeout_s``, as ``(subscription index, message)``, in order."""
        if not self._subs:                 # rcl refuses to wait on an empty set
            time.sleep(timeout_s)
            return []
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        ready = ws.get_ready_entities('subscription')
        out: list[tuple[int, Any]] = []
        if not ready:
            return out
        for i, sub in enumerate(self._subs):
            if sub.handle.pointer not in ready:
                continue
            while True:
                taken = sub.handle.take_message(sub.msg_type, self._raw)
                if taken is None:
                    break
                out.append((i, taken[0]))
        return out


def diagnostic_array(stamp, name: str, hardware_id: str, level: bytes, message: str,
                     values: dict[str, Any]) -> DiagnosticArray:
    """One status in an array; ``level`` is DiagnosticStatus.OK/WARN/ERROR (bytes)."""
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
    arr.status = [status]
    return arr


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter, declared once: default, description, range, read-only."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    #: Accept a number or a string (``-p pad_mu:=0.6`` arrives as a double); the value is
    #: handed to validate/apply as a string.
    number_or_string: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, read_only=self.read_only,
                                dynamic_typing=self.number_or_string)
        d.description = self.description
        if self.choices:
            d.description += f' One of: {", ".join(self.choices)}.'
        if self.range is not None:
            lo, hi = self.range
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.type = ParameterType.PARAMETER_INTEGER
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                d.type = ParameterType.PARAMETER_DOUBLE
                d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                             to_value=float(hi), step=0.0)]
        return d


def declare_parameters(node: Node, specs: Iterable[ParamSpec],
                       validate: Callable[[dict[str, Any]], None],
                       apply: Callable[[dict[str, Any], dict[str, Any]], None] | None = None
                       ) -> dict[str, Any]:
    """Declare ``specs`` and install one callback that validates, then applies, changes.

    ``validate(candidate)`` gets the full set of values with the change applied and raises
    ``ValueError`` to refuse it; the refused change leaves the old values in force and the reason
    is returned to the caller (and logged). ``apply(candidate, changed)`` runs only for an
    accepted change. Returns the initial values (also validated).
    """
    specs = list(specs)
    by_name = {s.name: s for s in specs}
    for s in specs:
        node.declare_parameter(s.name, s.default, s.descriptor())
    def value_of(spec: ParamSpec, value: Any) -> Any:
        if (spec.number_or_string and isinstance(value, (int, float))
                and not isinstance(value, bool)):
            return repr(float(value))
        return value

    values = {s.name: value_of(s, node.get_parameter(s.name).value) for s in specs}
    for s in specs:
        if s.choices and values[s.name] not in s.choices:
            raise ValueError(f'{s.name}={values[s.name]!r}: expected one of {s.choices}')
    validate(dict(values))

    def on_set(params) -> SetParametersResult:
        candidate = {s.name: value_of(s, node.get_parameter(s.name).value) for s in specs}
        changed = {}
        for p in params:
            if p.name in by_name:
                spec = by_name[p.name]
                value = value_of(spec, p.value)
                if spec.choices and value not in spec.choices:
                    return _refuse(node, f'{p.name}={value!r}: expected one of {spec.choices}')
                if spec.number_or_string and not isinstance(value, str):
                    return _refuse(node, f'{p.name}={value!r}: expected a number or a string')
                candidate[p.name] = value
                changed[p.name] = value
        try:
            validate(candidate)
        except ValueError as exc:
            return _refuse(node, str(exc))
        if apply is not None:
            apply(candidate, changed)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


def _refuse(node: Node, reason: str) -> SetParametersResult:
    node.get_logger().warn(f'parameter change refused: {reason}')
    return SetParametersResult(successful=False, reason=reason)


def running() -> bool:
    return not STOP.is_set() and rclpy.ok()


def run_node_process(make_node: Callable[[], Node], args=None) -> None:
    """``main()`` of a node process: init, spin, and an orderly stop on SIGINT/SIGTERM.

    rclpy's own signal handler shuts the context down at once, under a loop thread that may be
    inside a take or a publish (seen here as a segfault at exit). Here the signal only sets
    :data:`STOP`; the loops return, then the executor, the nodes and the context go in order.
    """
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    install_stop_signals()
    stop_with_parent()
    node = None
    refused = None
    try:
        node = make_node()
        spin_nodes(node, getattr(node, 'run', None))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:
        if node is not None:
            raise               # not a start-up parameter: a bug, keep its traceback
        refused = exc
    finally:
        if node is not None:
            io = getattr(node, 'io', None)
            if io is not None:
                io.destroy_node()
            node.destroy_node()
        rclpy.try_shutdown()
    if refused is not None:
        # A bad parameter at start is the user's input, not a crash: one line, exit code 2.
        print(f'{os.path.basename(sys.argv[0])}: refused to start: {refused}', file=sys.stderr)
        raise SystemExit(2)


def install_stop_signals() -> None:
    """SIGINT/SIGTERM set :data:`STOP`, by way of a pipe and a watcher thread.

    A Python signal handler runs in the main thread between two bytecodes - possibly inside
    ``STOP.wait()`` with the event's lock held - so calling ``STOP.set()`` there can deadlock on
    that same lock (seen: nodes hung for good on SIGTERM). The handler only writes a byte.
    """
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)

    def watch() -> None:
        os.read(read_fd, 1)
        STOP.set()

    threading.Thread(target=watch, name='ewb-stop-signal', daemon=True).start()

    def on_signal(_signum, _frame) -> None:
        try:
            os.write(write_fd, b'\0')
        except OSError:            # pipe full: a stop is already on its way
            pass

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


def stop_with_parent() -> None:
    """Ask the kernel for SIGTERM when the launcher named by :data:`PARENT_PID_ENV` dies.

    The launcher puts each node in its own session (so a terminal Ctrl-C reaches the launcher
    alone, which then stops the nodes in order); a launcher that is SIGKILLed would otherwise
    leave the nodes running, still publishing on the domain. Linux only; elsewhere a no-op.
    """
    parent = os.environ.get(PARENT_PID_ENV)
    if not parent:
        return
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError, ValueError):
        return
    # The launcher may have died between our fork and the prctl: no signal would come then.
    if str(os.getppid()) != parent:
        STOP.set()


def spin_nodes(main_node: Node, io_loop: Callable[[], None] | None = None) -> None:
    """Spin ``main_node`` on an executor while ``io_loop`` runs in this thread (Jazzy form)."""
    executor = SingleThreadedExecutor()
    executor.add_node(main_node)
    spinner = threading.Thread(target=_spin_quietly, args=(executor,), daemon=True)
    spinner.start()
    try:
        if io_loop is not None:
            io_loop()
        while running():
            STOP.wait(0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        # A thread still inside the C++ wait at interpreter exit aborts the process.
        spinner.join(timeout=2.0)


def _spin_quietly(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - a context shut down under the executor ends the spin
        if rclpy.ok():
            raise


def request_realtime_priority(node: Node, priority: int) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` (0 leaves it alone).

    The loop threads block in waits, so they cannot starve the machine; what they gain is being
    scheduled first when their sample arrives. Needs root or CAP_SYS_NICE; without it the node
    logs a warning and runs on with normal scheduling.
    """
    import os
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        node.get_logger().warn(f'realtime_priority={priority}: not granted ({exc}); '
                               'running with normal scheduling')
        return False
    return True
