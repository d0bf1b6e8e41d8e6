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
