"""The one realtime test of the suite: wall-clock timing on this shared 2-core VM is a
measurement (``make faults``), not a verdict, so this judges only what a host stall cannot
break - a controller killed mid-hold at mu_p 0.6 (the self-locking wedge) leaves the clamp force
below its limit, the plant names the dead controller in an ERROR within a second, and nothing is
left running."""

from __future__ import annotations

import numpy as np
import pytest

from ewb_plant.params import nominal_params
from ewb_testing import processes_on_domain

pytestmark = pytest.mark.timeout(300)


def test_a_controller_killed_in_a_realtime_run_is_contained_and_named(ewb_run, ewb_domain):
    ros = ewb_run('--mode', 'realtime', '--mu', '0.6', '--force', '30000', '--duration', '2.0',
                  '--fault', 'kill:controller@1.0').check()
    force = ros.column('clamp_force_N')
    assert len(force) > 1500                      # the run was recorded (most of its periods)
    assert np.nanmax(force) <= nominal_params().max_clamp_force_N
    wall = ros.figures['wall']
    (killed_at, what), = [a for a in wall['actions_s'] if 'killed' in a[1]]
    assert what == 'controller killed'
    at, message = wall['first_errors_s']['/ewb_plant']
    assert 0.0 <= at - killed_at <= 1.0, (at, killed_at, message)
    assert '/ewb_controller' in message, message
    assert processes_on_domain(ewb_domain) == []
