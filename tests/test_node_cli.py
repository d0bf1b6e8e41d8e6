"""The node executables' own options: --version, --help (parameters, nothing started) and a
refused stray argument; the tools' --version."""

from __future__ import annotations

import re
import subprocess

import pytest

from ros_support import BIN

NODES = {
    'ewb-plant': ('pad_mu', 'command_timeout_s', 'encoder_counts_per_rev', 'realtime_priority'),
    'ewb-controller': ('lambda_per_s', 'demand_timeout_s', 'encoder_timeout_s', 'corner_id'),
    'ewb-demand': ('profile', 'lookahead_s', 'status_clear_s'),
    'ewb-recorder': ('output', 'mode', 'snapshot_s'),
    'ewb-live': ('port',),
    'ewb-clock': ('corners',),
}


def run(*args):
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True,
                          timeout=60, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize('exe', [*NODES, 'ewb-sim', 'ewb-bag', 'ewb-bringup'])
def test_version(exe):
    r = run(exe, '--version')
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(rf'{exe} \d+\.\d+\.\d+', r.stdout.strip()), r.stdout


@pytest.mark.parametrize('exe', NODES)
def test_help_lists_the_parameters_without_starting_the_node(exe):
    r = run(exe, '--help')
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f'usage: {exe} ')
    for name in NODES[exe]:
        # Each as an entry with its default, and a description line under it.
        assert re.search(rf'^  {name} \(default .*\)\n      \S', r.stdout, re.M), name
    if exe in ('ewb-plant', 'ewb-controller'):
        assert 'also at runtime' in r.stdout      # pad_mu, the law's gains
    assert r.stderr == ''             # no node: nothing logged, no participant warnings


def test_a_stray_argument_is_refused_with_one_line():
    r = run('ewb-plant', 'pad_mu:=0.6')
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "ewb-plant: unknown argument 'pad_mu:=0.6' (node options go after --ros-args; "
        '--help lists them)']


@pytest.mark.parametrize('exe, given, closest', [
    ('ewb-controller', 'lamda_per_s', 'lambda_per_s'),
    ('ewb-plant', 'pad_mu_p', 'pad_mu'),
    ('ewb-demand', 'profil', 'profile'),
    ('ewb-recorder', 'ouput', 'output')])
def test_a_misspelled_parameter_is_refused_naming_the_closest(exe, given, closest):
    """rclpy would ignore an undeclared -p: a misspelled gain would run at its default."""
    r = run(exe, '--ros-args', '-p', f'{given}:=1.0')
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f'-p {given}' in lines[0] and f"'{closest}'" in lines[0], lines


def test_an_integer_literal_for_a_float_parameter_is_that_float_and_a_bad_one_is_named():
    # 50 for a float: taken (the node starts; --help shows it would be ignored otherwise).
    r = run('ewb-controller', '--ros-args', '-p', 'lambda_per_s:=-5')
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]       # one line
    assert 'lambda_per_s=-5.0' in r.stderr and 'must lie in' in r.stderr, r.stderr
    assert 'ParameterValue' not in r.stderr and 'Traceback' not in r.stderr
    r = run('ewb-controller', '--ros-args', '-p', 'lambda_per_s:=fast')
    assert r.returncode == 2 and "-p lambda_per_s:='fast': expected a number" in r.stderr, \
        r.stderr


def test_a_node_whose_run_has_ended_exits_by_itself_unless_told_to_linger(ros, tmp_path):
    """The plant with duration_s, started by a reader of its encoder and a writer of commands
    that never answers (lockstep waits lockstep_timeout_s once, then a period per period and
    goes on): it finishes its 50 periods and exits 0; with linger it stays (to serve late
    readers) until stopped."""
    from ewb_msgs_py import interface as ifc
    from ros_support import NodeProcess, Probe
    probe = Probe((ifc.ENCODER,))
    probe.publisher(ifc.MOTOR_VOLTAGE)
    params = {'duration_s': 0.05, 'lockstep_timeout_s': 0.05, 'command_source': 'nobody'}
    try:
        plant = NodeProcess('plant', 'ewb-plant', params, tmp_path)
        assert plant.proc.wait(120) == 0, plant.log()[-1500:]
        assert 'finished after 50 steps' in plant.log()
        lingering = NodeProcess('lingering', 'ewb-plant', {**params, 'linger': True}, tmp_path)
        probe.wait_for(lambda: 'finished after 50 steps' in lingering.log(), 120,
                       'the lingering plant to finish')
        late = Probe((ifc.ENCODER,))                    # a reader that comes afterwards
        try:
            # 51 samples and the end-of-run marker, from the lingering writer's history.
            late.wait_for(lambda: late.count(ifc.ENCODER) == 52, 60, 'the history')
        finally:
            late.close()
        assert lingering.alive()
        assert lingering.stop() == 0
    finally:
        probe.close()
