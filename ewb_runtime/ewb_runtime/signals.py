"""Stop signals of a node process (standard library only: installed before anything heavy is
imported, so a stop that arrives during start-up is an orderly stop, not a traceback)."""

from __future__ import annotations

import os
import signal
import threading
from typing import Any, Callable

__all__ = ['STOP', 'PARENT_PID_ENV', 'install_stop_signals', 'stop_with_parent', 'stopping',
           'request_stop', 'on_stop', 'version_of']

#: Set by SIGINT/SIGTERM in a node process; every loop checks it.
STOP = threading.Event()

#: A launcher that sets this to its own pid gets the node stopped (SIGTERM) when it dies.
PARENT_PID_ENV = 'EWB_PARENT_PID'

_installed = False
#: Set by the signal handler itself (a plain assignment takes no lock): the loops see a stop
#: even when the watcher thread that sets :data:`STOP` cannot run yet (its CPU taken by
#: SCHED_FIFO threads).
stop_requested = False


def stopping() -> bool:
    return stop_requested or STOP.is_set()


_wakers: list[Callable[[], None]] = []


def on_stop(waker: Callable[[], None]) -> None:
    """Call ``waker`` when a stop is requested (from the requesting thread), so that a loop
    blocked in a middleware wait returns at once rather than at its timeout (measured: a player
    waiting 0.1 s on /clock, a recorder 0.1 s on its topics, at every stop of a run)."""
    _wakers.append(waker)
    if STOP.is_set():
        waker()


#: A stop still under way this long after it was requested gets every thread's stack written to
#: the node's stderr (its log): the launcher escalates at 5 s (SIGTERM, then SIGKILL at 7 s), and
#: a process killed there leaves no trace of where it hung otherwise.
STOP_DUMP_S = 4.5


def request_stop() -> None:
    """Set :data:`STOP` and wake every loop registered with :func:`on_stop`."""
    if not STOP.is_set():
        import faulthandler
        try:
            # faulthandler's own C thread: it needs no GIL, so a hang holding it is seen too.
            faulthandler.dump_traceback_later(STOP_DUMP_S, exit=False)
        except (RuntimeError, ValueError, OSError):      # no usable stderr
            pass
    STOP.set()
    for waker in list(_wakers):
        try:
            waker()
        except Exception:  # noqa: BLE001 - a loop whose middleware is already gone
            pass


def install_stop_signals() -> None:
    """SIGINT/SIGTERM set :data:`STOP`, by way of a pipe and a watcher thread.

    A Python signal handler runs in the main thread between two bytecodes - possibly inside
    ``STOP.wait()`` with the event's lock held - so calling ``STOP.set()`` there can deadlock on
    that same lock (seen: nodes hung for good on SIGTERM). The handler only writes a byte.
    And it runs only when the main thread is back in Python - never while the loop is blocked
    in the middleware's wait - so the pipe is also the interpreter's wake-up fd, which its C
    handler writes at once: the watcher wakes, and :func:`request_stop` wakes the loop.
    """
    global _installed
    if _installed:
        return
    _installed = True
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    try:
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    except ValueError:           # not the main thread: the handler's own byte still comes
        pass

    stops = {0, int(signal.SIGINT), int(signal.SIGTERM)}

    def watch() -> None:
        # The wake-up fd gets the number of any signal with a Python handler: only ours stop.
        while os.read(read_fd, 1)[0] not in stops:
            pass
        request_stop()

    threading.Thread(target=watch, name='ewb-stop-signal', daemon=True).start()

    def on_signal(_signum: int, _frame: Any) -> None:
        global stop_requested
        stop_requested = True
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
        request_stop()


def version_of(package: str) -> str:
    """``'%(prog)s X.Y.Z'`` for argparse's version action (the installed distribution's)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return f'%(prog)s {version(package)}'
    except PackageNotFoundError:
        return '%(prog)s (not installed)'
