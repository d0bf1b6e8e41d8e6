"""Scheduling of a node's threads for the 1 kHz loop: SCHED_FIFO, and the garbage collector.

Priority: on two cores, a SCHED_FIFO loop thread that waits for a sample which a
normal-priority Fast DDS receive thread must deliver is a priority inversion (the receive thread
waits behind every ordinary process). So is any thread of the process that holds the GIL: the
executor's thread (parameters, services, diagnostics) preempted by an ordinary process while it
holds the GIL stalls the loop for as long (seen: 10 ms gaps in the commands with other work on
the machine). :func:`request_realtime_priority` therefore puts every thread of the process under
SCHED_FIFO - the loop at ``priority``, the middleware's threads (created by then: rclpy.init and
the node make them) at ``priority - 1``, the executor's at ``priority - 2`` - and shortens the
interpreter's switch interval, so a thread that wants the GIL waits 0.5 ms for it, not 5 ms.

Garbage collection: CPython's cyclic collector can pause for milliseconds, fed by every message
allocated. :func:`quiet_gc` freezes what start-up allocated (the collector never scans it again)
and raises the young-generation threshold; the loop allocates few container objects per period,
so collections become rare and short.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
from pathlib import Path
from typing import Any

__all__ = ['request_realtime_priority', 'quiet_gc', 'thread_ids']


def thread_ids() -> list[int]:
    """Kernel thread ids of this process."""
    try:
        return sorted(int(p.name) for p in Path('/proc/self/task').iterdir())
    except OSError:
        return [threading.get_native_id()]


def _named_tids(names: tuple[str, ...]) -> set[int]:
    return {t.native_id for t in threading.enumerate()
            if t.name in names and t.native_id is not None}


def request_realtime_priority(logger: Any, priority: int,
                              background_threads: tuple[str, ...] = ('ewb-executor',)) -> bool:
    """SCHED_FIFO for the calling thread at ``priority``, the process' other threads (DDS) one
    below, the threads named in ``background_threads`` two below.

    ``priority`` 0 leaves everything alone. Needs root or CAP_SYS_NICE; without it the node
    logs one warning and runs on with normal scheduling.
    """
    if priority <= 0:
        return False
    me = threading.get_native_id()
    background = _named_tids(background_threads)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        for tid in thread_ids():
            if tid == me:
                continue
            level = priority - 2 if tid in background else priority - 1
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, level)))
            except ProcessLookupError:      # a thread that ended meanwhile
                pass
        sys.setswitchinterval(0.0005)
    except (PermissionError, OSError, AttributeError) as exc:
        logger.warn(f'realtime_priority={priority}: not granted ({exc}); running with '
                    'normal scheduling')
        return False
    return True


def quiet_gc() -> None:
    """Freeze start-up objects and make young collections rare (see the module docstring)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(50_000, 50, 100)
