"""A node process stops on a burst of SIGTERM/SIGINT (ewb_runtime.signals.install_stop_signals).

Signals come in bursts: a launcher's SIGINT, then its SIGTERM, the kernel's parent-death SIGTERM,
a user's second Ctrl-C. A handler that called ``STOP.set()`` itself was re-entered inside the
first call, with the event's lock held, and deadlocked for good (seen with py-spy on hung nodes;
this test's burst hung 2 of 20 such processes).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

CHILD = """
import sys, time
from ewb_runtime import signals as runtime
runtime.install_stop_signals()
print('ready', flush=True)
while not runtime.STOP.is_set():
    runtime.STOP.wait(1e-5)
print('stopped', flush=True)
"""


def _stops(trials: int) -> int:
    stopped = 0
    for _ in range(trials):
        proc = subprocess.Popen([sys.executable, '-c', CHILD], stdout=subprocess.PIPE,
                                text=True, stdin=subprocess.DEVNULL)
        assert proc.stdout.readline().strip() == 'ready'
        time.sleep(0.05)
        for sig in (signal.SIGTERM, signal.SIGINT) * 20:
            proc.send_signal(sig)
        try:
            out, _ = proc.communicate(timeout=5)
            stopped += out.strip() == 'stopped' and proc.returncode == 0
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
    return stopped


def test_a_burst_of_stop_signals_always_stops_the_process(report):
    trials = 20
    stopped = _stops(trials)
    report(f'burst of 40 SIGTERM/SIGINT: {stopped}/{trials} processes stopped')
    assert stopped == trials

