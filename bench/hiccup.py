"""The machine's own scheduling hiccups (a bench helper, issue 9): a process with one thread
at SCHED_FIFO above every node's priority sleeps to each 1 ms deadline and records how late it
woke - cyclictest's measurement, in Python (``python hiccup.py SECONDS [PRIORITY]``; JSON on
stdout, also when ended early by SIGTERM). It has one thread (no GIL contention), allocates
nothing on its path and uses no middleware, so a stall it sees is the kernel's or the
hypervisor's, and a node's stall at the same moment is not the node's doing.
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


def main() -> None:
    seconds = float(sys.argv[1])
    priority = int(sys.argv[2]) if len(sys.argv) > 2 else 90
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
    wall0 = time.time()
    t0 = time.monotonic()
    for k in range(n):
        deadline = t0 + (k + 1) * period
        time.sleep(max(0.0, deadline - time.monotonic()))
        late[k] = time.monotonic() - deadline
        if stop:
            n, late = k + 1, late[:k + 1]
            break
    events, k = [], 0
    while k < n:                      # one event per stall (the periods after it catch up)
        if late[k] >= EVENT_S:
            j = k
            while j + 1 < n and late[j + 1] >= EVENT_S:
                j += 1
            events.append({'wall_s': wall0 + (k + 1) * period,
                           'late_ms': 1e3 * max(late[k:j + 1])})
            k = j + 1
        else:
            k += 1
    s = sorted(late)
    print(json.dumps({'fifo': fifo, 'seconds': n * period, 'p50_us': 1e6 * s[n // 2],
                      'p99_us': 1e6 * s[int(0.99 * n)], 'p999_us': 1e6 * s[int(0.999 * n)],
                      'max_ms': 1e3 * s[-1], 'stalls_over_5ms': len(events),
                      'stalls_over_20ms': sum(1 for e in events if e['late_ms'] >= 20.0),
                      'events': events}))


if __name__ == '__main__':
    main()
