"""The process around a node: init, spin, an orderly stop on SIGINT/SIGTERM, parent death.

rclpy's own signal handler shuts the context down at once, under a loop thread that may be
inside a take or a publish (seen here as a segfault at exit). Here a signal only sets
:data:`STOP`; the loops return, then the executor, the node and the context go in order.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
from typing import Any, Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from ewb_runtime.middleware import choose_middleware
from ewb_runtime.signals import (PARENT_PID_ENV, STOP, install_stop_signals, stop_with_parent,
                                 stopping)

__all__ = ['STOP', 'PARENT_PID_ENV', 'TEARDOWN_STALLED_EXIT', 'running', 'run_node_process',
           'install_stop_signals', 'stop_with_parent', 'StartupRefused']


class StartupRefused(Exception):
    """The node cannot start with the input it was given (a parameter, a file): exit code 2."""


def running() -> bool:
    return not stopping() and rclpy.ok()


def run_node_process(make_node: Callable[[], Node], args: list[str] | None = None) -> None:
    """``main()`` of a node process; ``make_node()`` builds it, ``node.run()`` is its loop.

    A ``ValueError``/``OSError``/``ParameterException`` while the node is being built, or a
    :class:`StartupRefused`, is the user's input, not a crash: one line on stderr naming it,
    exit code 2, nothing published.
    """
    from rclpy.signals import SignalHandlerOptions
    install_stop_signals()           # a no-op if the entry point did it already
    stop_with_parent()
    choose_middleware()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:      # rcl's RCLError: e.g. an unparsable '-p name:=value'
        name = os.path.basename(sys.argv[0])
        print(f'{name}: refused to start: {_one_line(exc).split(", at ")[0]}', file=sys.stderr)
        raise SystemExit(2) from None
    node: Any = None
    refused: BaseException | None = None
    try:
        try:
            node = make_node()
        except (ValueError, OSError, ParameterException, StartupRefused) as exc:
            refused = exc
        else:
            _spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        faulthandler.cancel_dump_traceback_later()       # the stop is done (signals.STOP_DUMP_S)
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
        # Outputs acknowledged (or their flush timed out) and closed: what is left is the
        # middleware's teardown, bounded (see _bound_teardown).
        _bound_teardown()
        if node is not None:
            for companion in getattr(node, 'companions', ()):
                companion.destroy_node()
            node.destroy_node()
        rclpy.try_shutdown()
        _teardown_done()
    if refused is not None:
        name = os.path.basename(sys.argv[0])
        print(f'{name}: refused to start: {_one_line(refused)}', file=sys.stderr)
        raise SystemExit(2)
    # Everything is closed (outputs acknowledged or FLUSH_TIMEOUT_S spent, node destroyed,
    # rclpy shut down, logging finalised): the interpreter's own teardown adds nothing but
    # 0.15-0.25 s per process (measured; the middleware's static destructors, module
    # teardown) to every stop. Coverage of node subprocesses is not collected (atexit skipped).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


#: The middleware's teardown (destroy the node, shut rclpy down) gets this long; then
#: faulthandler writes every thread's stack to the log, and SIGALRM ends the process.
TEARDOWN_S = 2.0
#: How a node process whose teardown stalled - after its outputs were flushed and its files
#: closed - ends (Popen's returncode: killed by SIGALRM). Nothing is lost by then, so
#: ewb-bringup reports it and does not fail the run. Seen: nodes stuck in rclpy's
#: destroy_node (the rcl node's fini) holding the GIL, SIGKILLed 7 s into the stop - a plant
#: after a lockstep run, a plant and a controller after realtime runs (~1 in 30 stops under
#: the suite's load; once in 85 realtime runs alone). Holding the GIL is why neither a Python
#: thread nor a Python signal handler can end it: the kernel's default action for SIGALRM
#: and faulthandler's C thread need no GIL.
TEARDOWN_STALLED_EXIT = -signal.SIGALRM


def _bound_teardown() -> None:
    faulthandler.dump_traceback_later(TEARDOWN_S, exit=False)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.setitimer(signal.ITIMER_REAL, TEARDOWN_S + 0.3)


def _teardown_done() -> None:
    signal.setitimer(signal.ITIMER_REAL, 0.0)
    faulthandler.cancel_dump_traceback_later()


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename is not None:
        text = f'{exc.filename}: {exc.strerror}'
    return ' '.join(text.split())


def _spin(node: Any) -> None:
    """Spin ``node`` on an executor thread while ``node.run()`` runs in this one (Jazzy form).
    A node that stands for several (the vehicle serves each corner's plant under the corner
    plant's own name) lists them in ``companions``: they are spun alike."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    for companion in getattr(node, 'companions', ()):
        executor.add_node(companion)
    closing = threading.Event()
    spinner = threading.Thread(target=_spin_quietly, args=(executor, closing), daemon=True,
                               name='ewb-executor')
    spinner.start()
    try:
        run = getattr(node, 'run', None)
        if run is not None:
            run()
        # A node whose run has ended exits by itself, unless it stays to serve late readers.
        keep = getattr(node, 'keep_running', None)
        while running() and (keep is None or keep()):
            STOP.wait(0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        closing.set()
        executor.shutdown(timeout_sec=1.0)
        # A thread still inside the C++ wait at interpreter exit aborts the process.
        spinner.join(timeout=2.0)


def _spin_quietly(executor: SingleThreadedExecutor, closing: threading.Event) -> None:
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - entities destroyed under the executor end the spin
        if rclpy.ok() and not closing.is_set():
            raise
