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

CPU wake-up latency: on this VM an idle vCPU halts, and a halted vCPU is woken by the
hypervisor - late, and by a varying amount. A loop that sleeps between its periods pays that
on almost every period, and so does every DDS hop to a process that waits on another CPU.
:func:`hold_cpu_latency` asks the kernel (PM QoS, the ``/dev/cpu_dma_latency`` request that
cyclictest makes) for a wake-up latency bound while the process runs; 0 keeps idle CPUs in
their polling state instead of halting. Measured here, alternated: late realtime periods
0.48-0.49 % with the request against 2.5-4.9 % without (30 s runs); lockstep 2.21-2.25x real
time against 1.59-1.62x, the take-loop echo 9.6-10.8 k round trips/s against 3.6-3.9 k. The
price is idle CPUs that spin while the loop runs; the request ends with the process.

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

__all__ = ['request_realtime_priority', 'hold_cpu_latency', 'release_cpu_latency', 'quiet_gc',
           'thread_ids']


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


#: The open PM QoS request (the kernel drops it when the file is closed, at the latest at exit).
_cpu_latency_fd: int | None = None


def hold_cpu_latency(logger: Any, latency_us: int,
                     device: str = '/dev/cpu_dma_latency') -> bool:
    """Hold a PM QoS request for at most ``latency_us`` of CPU wake-up latency until the process
    ends (see the module docstring); a second call replaces the first request. ``latency_us``
    below 0 leaves the CPUs alone. Needs root; without it the node logs one warning and runs on.
    """
    global _cpu_latency_fd
    if latency_us < 0:
        return False
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
        try:
            os.write(fd, int(latency_us).to_bytes(4, sys.byteorder, signed=True))
        except OSError:
            os.close(fd)
            raise
    except OSError as exc:
        logger.warn(f'cpu_latency_us={latency_us}: not granted ({exc}); idle CPUs may halt')
        return False
    if _cpu_latency_fd is not None:
        os.close(_cpu_latency_fd)
    _cpu_latency_fd = fd
    return True


def release_cpu_latency() -> None:
    """End the request :func:`hold_cpu_latency` made, if any."""
    global _cpu_latency_fd
    if _cpu_latency_fd is not None:
        os.close(_cpu_latency_fd)
        _cpu_latency_fd = None


def quiet_gc() -> None:
    """Freeze start-up objects and make young collections rare (see the module docstring)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(50_000, 50, 100)
