"""Integration tests of YOUR controller against the EWB corner, on its topics - copy and adapt.

Run them as any pytest file (the fixtures come with the suite's ``ewb_testing`` package, no
conftest needed)::

    .venv/bin/python -m pytest examples/test_my_controller.py

Each test gets a DDS domain of its own and a directory of its own, so they run in parallel
(``-n``) and never see another test's nodes. Everything here runs in lockstep: simulated
time, the same numbers on every run and every machine, so every assertion is exact.

The law under test is ``examples/my_law.py`` (``my_law:AnglePD``), found through PYTHONPATH;
put yours there (``--controller package.module:Class``), or run your own node and use
``--controller external`` (docs/byo_controller.md).
"""

from __future__ import annotations

import os
from pathlib import Path

from ewb_msgs_py import interface as ifc
from ewb_testing import assert_same_run

HERE = Path(__file__).resolve().parent
#: The law's module directory on the nodes' path (and the offline run's).
ENV = {**os.environ, 'PYTHONPATH': os.pathsep.join(
    [str(HERE), *filter(None, [os.environ.get('PYTHONPATH')])])}
LAW = ('--controller', 'my_law:AnglePD')


def test_my_law_through_the_nodes_is_its_offline_run(ewb_run, ewb_offline):
    """Over DDS, every node its own process, in lockstep: the trace equals ``ewb-sim run`` of
    the same options at every step (1e-9 relative) - the topics add nothing and lose
    nothing."""
    args = (*LAW, '--force', '20000', '--mu', '0.35', '--duration', '0.3')
    ros = ewb_run(*args, env=ENV).check()
    off = ewb_offline(*args, env=ENV).check()
    assert_same_run(ros, off)
    m = ros.metrics
    assert m['settling_time_s'] is not None and m['settling_time_s'] <= 0.1
    assert m['overshoot_pct'] <= 2.0 and abs(m['steady_state_error_N']) <= 0.02 * 20000


def test_my_law_killed_mid_hold_is_contained(ewb_run, ewb_offline):
    """The controller process SIGKILLed at 0.2 s of simulated time: the plant's driver stops
    applying its last command after the command timeout, releases the brake, and says so on
    /diagnostics - at exact simulated instants, the same offline."""
    args = (*LAW, '--force', '20000', '--duration', '0.6', '--fault', 'kill:controller@0.2')
    ros = ewb_run(*args, env=ENV).check()
    off = ewb_offline(*args, env=ENV).check()
    assert_same_run(ros, off)
    f = ros.figures
    assert f['onsets_s'] == off.figures['onsets_s']
    # Killed as the plant reached 0.2 s, before it answered that sample: its last command is
    # the one of 0.199 s, stale once older than the 10 ms command timeout - in the period of
    # 0.210 s, when the plant releases and names the silence.
    last_command_s, timeout_s, period_s = 0.199, 0.010, 0.001
    assert ros.onset('plant:command') == round(last_command_s + timeout_s + period_s, 9)
    assert max(f['max_clamp_force_N'].values()) <= 60000.0
    assert ros.column('clamp_force_N')[-1] <= 100.0                 # released


def test_the_plant_publishes_what_my_controller_reads(ewb_node, ewb_probe):
    """One node at a time: the plant alone, with this test as its controller. A probe reads
    the encoder and answers each sample with 1 V stamped like it, as a controller must; the
    plant steps only on an answer (lockstep), so it steps exactly as often as it is
    answered."""
    probe = ewb_probe((ifc.ENCODER, ifc.CLAMP_FORCE))
    answer = probe.publisher(ifc.MOTOR_VOLTAGE)
    plant = ewb_node('plant', 'ewb-plant', {'duration_s': 0.1, 'command_source': ''})
    answered: set[int] = set()
    while plant.alive():
        for _, sample in probe.messages(ifc.ENCODER):
            t_ns = ifc.stamp_to_ns(sample.header.stamp)
            if sample.position and t_ns not in answered:
                answered.add(t_ns)
                msg = ifc.Vector3Stamped()
                msg.header.stamp = sample.header.stamp
                msg.vector.x = 1.0
                answer.publish(msg)
        probe.wait_for(lambda: not plant.alive() or any(
            ifc.stamp_to_ns(m.header.stamp) not in answered
            for _, m in probe.messages(ifc.ENCODER) if m.position), 60, 'the next sample')
    assert len(answered) == 101                          # t = 0 to 0.1 s at 1 kHz
    forces = [m.wrench.force.z for _, m in probe.messages(ifc.CLAMP_FORCE)]
    assert len(forces) == 101 and forces[0] == 0.0 and forces[-1] > 0.0   # 1 V closes it
