"""The one realtime test of the suite. Wall-clock timing on this shared 2-core VM is a
measurement (``make faults``), not a verdict, so this judges only what a host stall cannot
break: a controller killed mid-hold at mu_p 0.6 (the self-locking wedge) leaves the clamp force
below its limit, the plant names the dead controller in an ERROR within a second, the loops ran
under the scheduling ewb-bringup asks for, and nothing is left running."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ewb_plant.params import nominal_params
from ewb_testing import Run, processes_on_domain, status_values
from ros_support import BIN, holds_cpu_latency_request, node_children

pytestmark = pytest.mark.timeout(300)


def test_a_controller_killed_in_a_realtime_run_is_contained_and_named(tmp_path, ewb_domain,
                                                                      ewb_probe):
    out = tmp_path / 'run'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ewb_domain))
    command = [str(BIN / 'ewb-bringup'), '--mode', 'realtime', '--mu', '0.6', '--force', '30000',
               '--duration', '3.0', '--fault', 'kill:controller@2.0', '--out', str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=env)
    try:
        probe = ewb_probe((ifc.DIAGNOSTICS,))

        def running(name: str) -> bool:
            return any(float(status_values(st).get('sim_time_s', 0)) > 0.5
                       for _, st in probe.statuses(name))
        probe.wait_for(lambda: running('/ewb_plant'), 60, 'the realtime run')
        children = node_children(proc.pid)
        if os.geteuid() == 0:                      # (without the privilege the nodes warn)
            # As ewb-bringup runs a realtime loop: the loops first, then the demand they time
            # out, then the bag (each process' main thread); the loops hold the CPU latency
            # request, the recorder does not.
            want = {'plant': (os.SCHED_FIFO, 50), 'controller': (os.SCHED_FIFO, 50),
                    'demand': (os.SCHED_FIFO, 45), 'recorder': (os.SCHED_FIFO, 40)}
            got = {n: (os.sched_getscheduler(children[n]),
                       os.sched_getparam(children[n]).sched_priority) for n in want}
            assert got == want
            assert holds_cpu_latency_request(children['plant'])
            assert holds_cpu_latency_request(children['controller'])
            assert not holds_cpu_latency_request(children['recorder'])
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    run = Run(out, proc.returncode, stdout, stderr, command).check()
    force = run.column('clamp_force_N')
    assert len(force) > 2000                      # the run was recorded (most of its periods)
    assert np.nanmax(force) <= nominal_params().max_clamp_force_N
    wall = run.figures['wall']
    (killed_at, what), = [a for a in wall['actions_s'] if 'killed' in a[1]]
    assert what == 'controller killed'
    at, message = wall['first_errors_s']['/ewb_plant']
    assert 0.0 <= at - killed_at <= 1.0, (at, killed_at, message)
    assert '/ewb_controller' in message, message
    assert json.loads((out / 'timing.json').read_text())['failsafe_entries'] >= 1
    assert processes_on_domain(ewb_domain) == []
