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

#: As a node process ends (ewb_runtime.process): os._exit once its work is done, so the rest
#: of a burst cannot land in the interpreter's own teardown, where the default handlers are back
#: (a sender descheduled mid-burst by this VM's stalls delivered its last signals there).
CHILD = """
import os, sys, time
from ewb_runtime import signals as runtime
runtime.install_stop_signals()
print('ready', flush=True)
while not runtime.STOP.is_set():
    runtime.STOP.wait(1e-5)
print('stopped', flush=True)
os._exit(0)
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



WAITER = """
import sys, time, rclpy
from ewb_runtime import signals as runtime
from ewb_runtime.take_loop import TakeLoop
from ewb_msgs_py import interface as ifc
from rclpy.signals import SignalHandlerOptions
runtime.install_stop_signals()
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)     # as the nodes do
node = rclpy.create_node('take_loop_waiter')
loop = TakeLoop(node)
loop.subscribe(ifc.Clock, '/take_loop_waiter_topic', ifc.CLOCK_QOS, lambda d, i: None)
print('ready', flush=True)
t0 = time.monotonic()
loop.spin_once(30.0)            # nothing is ever published on that topic
print(f'{time.monotonic() - t0:.3f} {runtime.STOP.is_set()}', flush=True)
"""


def test_a_stop_wakes_a_take_loop_blocked_in_its_wait():
    """A loop blocked in the middleware's wait returns on SIGINT, not at its timeout (the stop
    of every node used to wait out its loop's 0.1 s timeout)."""
    proc = subprocess.Popen([sys.executable, '-c', WAITER], stdout=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    waited, stopped = out.split()
    assert stopped == 'True'
    assert 0.4 <= float(waited) < 10.0, waited      # woken by the stop, far from its 30 s


def test_a_stalled_teardown_ends_the_process_with_its_stacks_in_the_log():
    """The middleware's teardown (after the outputs were flushed and the files closed) is
    bounded even while the GIL is held (as in the hang seen in rclpy's destroy_node): the
    process writes every thread's stack to stderr and ends killed by SIGALRM
    (TEARDOWN_STALLED_EXIT), which ewb-bringup reports without failing the run."""
    from ewb_runtime import process
    # A C call that holds the GIL for 30 s: a busy regular expression on a long string.
    code = ("import re; from ewb_runtime import process; process._bound_teardown(); "
            "re.match(r'(a+)+b', 'a' * 40)")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert r.returncode == process.TEARDOWN_STALLED_EXIT, (r.returncode, r.stderr)
    assert time.monotonic() - t0 < 60.0                # not the regular expression's end
    assert 'Timeout (0:00:02)!' in r.stderr and '<module>' in r.stderr, r.stderr  # the stacks
