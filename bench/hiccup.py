"""The machine's own scheduling hiccups (a bench helper): a process with one thread
at SCHED_FIFO above every node's priority sleeps to each 1 ms deadline and records how late it
woke - cyclictest's measurement, in Python (``python hiccup.py SECONDS [PRIORITY] [CPU]``;
JSON on stdout, also when ended early by SIGTERM). It has one thread (no GIL contention),
allocates nothing on its path and uses no middleware, so a stall it sees is the kernel's or the
hypervisor's, and a node's stall at the same moment is not the node's doing.

A sleeper sees only the stalls of the CPU its timer fires on: when the hypervisor does not run
one vCPU, the guest's other vCPU runs on, and so does a sleeper there. Given ``CPU`` it is
pinned to that CPU (the bench runs one per CPU), and it reads that CPU's steal time - the time
the hypervisor reports it did not run the vCPU although the guest had work for it - from
``/proc/stat`` every 100 periods, so each stall is shown with the steal around it.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import sys
import time

#: A stall at least this late is an event (start, lateness), listed with its wall time.
EVENT_S = 0.005
#: A wake-up at least this late is listed as (deadline's wall time s, lateness us): the bench
#: sets the nodes' late periods beside them, and a stall of the CPU under 1 ms is seen only
#: in part (only a deadline inside it shows, and only the rest of it after that deadline).
WAKE_S = 0.0002
#: Periods between two readings of the CPU's steal time.
STEAL_EVERY = 100
#: /proc/stat counts in USER_HZ ticks (100 per second on Linux).
TICK_MS = 1000.0 / os.sysconf('SC_CLK_TCK')


def steal_ms(cpu: int | None) -> float:
    """Steal time so far of ``cpu`` (or of all CPUs together), ms; NaN where not reported."""
    key = 'cpu' if cpu is None else f'cpu{cpu}'
    try:
        with open('/proc/stat') as f:
            for line in f:
                fields = line.split()
                if fields[0] == key:
                    return float(fields[8]) * TICK_MS if len(fields) > 8 else float('nan')
    except OSError:
        pass
    return float('nan')


def main() -> None:
    seconds = float(sys.argv[1])
    priority = int(sys.argv[2]) if len(sys.argv) > 2 else 90
    cpu = int(sys.argv[3]) if len(sys.argv) > 3 else None
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
    except (PermissionError, OSError):
        fifo = False
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))    # SIGTERM: end, and report
    gc.disable()
    period = 0.001
    n = int(seconds / period)
    late = [0.0] * n
    steal = [0.0] * (n // STEAL_EVERY + 2)     # steal[i]: before period i * STEAL_EVERY
    steal[0] = steal_ms(cpu)
    wall0 = time.time()
    t0 = time.monotonic()
    for k in range(n):
        deadline = t0 + (k + 1) * period
        time.sleep(max(0.0, deadline - time.monotonic()))
        late[k] = time.monotonic() - deadline
        if (k + 1) % STEAL_EVERY == 0:
            steal[(k + 1) // STEAL_EVERY] = steal_ms(cpu)
        if stop:
            n, late = k + 1, late[:k + 1]
            break
    last = n // STEAL_EVERY
    if n % STEAL_EVERY:
        last += 1
        steal[last] = steal_ms(cpu)
    events, k = [], 0
    while k < n:                      # one event per stall (the periods after it catch up)
        if late[k] >= EVENT_S:
            j = k
            while j + 1 < n and late[j + 1] >= EVENT_S:
                j += 1
            # The steal readings around the stall: from the one before it to the one after.
            i0, i1 = k // STEAL_EVERY, min(last, j // STEAL_EVERY + 1)
            events.append({'wall_s': wall0 + (k + 1) * period,
                           'late_ms': 1e3 * max(late[k:j + 1]),
                           'steal_ms_around': steal[i1] - steal[i0],
                           'window_ms': (i1 - i0) * STEAL_EVERY * 1e3 * period})
            k = j + 1
        else:
            k += 1
    wakes = [[wall0 + (k + 1) * period, round(1e6 * late[k])]
             for k in range(n) if late[k] >= WAKE_S]
    s = sorted(late)
    print(json.dumps({'fifo': fifo, 'cpu': cpu, 'seconds': n * period,
                      'p50_us': 1e6 * s[n // 2], 'p99_us': 1e6 * s[int(0.99 * n)],
                      'p999_us': 1e6 * s[int(0.999 * n)], 'max_ms': 1e3 * s[-1],
                      'steal_ms': steal[last] - steal[0],
                      'stalls_over_5ms': len(events),
                      'stalls_over_20ms': sum(1 for e in events if e['late_ms'] >= 20.0),
                      'events': events, 'wakes': wakes}))


if __name__ == '__main__':
    main()
