"""An external controller: a node outside the suite, on the topic contract alone.

``ewb-bringup --controller external[:NODE]`` starts everything but the controller, waits for a
writer on ewb/motor_voltage that answers the encoder, and runs the scenario. The controller
here (tests/external_controller.py) imports nothing of the suite; in lockstep its run equals,
at every step, the same law run offline as a plug-in, which proves the contract is enough.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ewb_testing import NodeProcess, assert_same_run

pytestmark = pytest.mark.timeout(300)

HERE = Path(__file__).resolve().parent
NODE = HERE / 'external_controller.py'
ARGS = ('--force', '20000', '--mu', '0.3', '--duration', '0.3')

#: The external node's law as a plug-in, for the offline twin of the run.
TWIN = """
    import math

    from ewb_controller.base import NEEDS_ENCODER, ControlOutput
    from external_controller import voltage


    class ExternalPD:
        name = 'external-pd'
        needs = frozenset({NEEDS_ENCODER})

        def __init__(self, params, period_s):
            pass

        def reset(self):
            pass

        def update(self, t_s, m, demand_N):
            u = voltage(m.motor_angle_rad, m.motor_rate_rad_s, demand_N)
            return ControlOutput(u, abs(u) >= 12.0, math.nan, math.nan, math.nan, math.nan,
                                 math.nan)
    """


def test_the_external_controller_imports_nothing_of_the_suite():
    tree = ast.parse(NODE.read_text())
    modules = {a.name.split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
               for a in n.names}
    modules |= {n.module.split('.')[0] for n in ast.walk(tree)
                if isinstance(n, ast.ImportFrom) and n.module}
    assert not {m for m in modules if m.startswith('ewb')}, modules
    assert modules <= {'__future__', 'bisect', 'sys', 'rclpy', 'geometry_msgs',
                       'sensor_msgs'}, modules


@pytest.mark.parametrize('spec', ['external:/my_controller', 'external'])
def test_bringup_drives_an_external_controller_and_equals_its_offline_twin(
        tmp_path, ewb_domain, ewb_run, ewb_offline, spec):
    twin_dir = tmp_path / 'twin'
    twin_dir.mkdir()
    (twin_dir / 'external_twin.py').write_text(textwrap.dedent(TWIN).lstrip())
    node = _external_node(tmp_path, ewb_domain)
    try:
        ros = ewb_run('--controller', spec, *ARGS).check()
    finally:
        code = node.stop()
    assert code == 0, node.log()[-2000:]
    assert 'answered 301 samples' in node.log()         # t = 0 to 0.3 s, every sample once
    env = {**os.environ, 'PYTHONPATH': f'{twin_dir}{os.pathsep}{HERE}'}
    off = ewb_offline('--controller', 'external_twin:ExternalPD', *ARGS, env=env).check()
    assert_same_run(ros, off)
    m = ros.metrics
    assert m['settling_time_s'] is not None and m['settling_time_s'] < 0.2
    assert m['settling_time_s'] == pytest.approx(off.metrics['settling_time_s'], rel=1e-9)
    assert spec in ros.stdout


def _external_node(tmp_path, ewb_domain):
    """tests/external_controller.py as its own process on the run's domain."""
    return NodeProcess('external', 'python', {}, tmp_path,
                       extra_env={'ROS_DOMAIN_ID': str(ewb_domain)},
                       argv0=str(NODE), prefix=[sys.executable])


def test_without_the_external_controller_the_launcher_names_what_it_waited_for(
        tmp_path, ewb_domain):
    from ewb_testing import processes_on_domain
    r = subprocess.run([str(Path(sys.executable).parent / 'ewb-bringup'), '--controller',
                        'external:/nobody', *ARGS, '--out', str(tmp_path / 'x'),
                        '--timeout', '8'], capture_output=True, text=True, timeout=120,
                       stdin=subprocess.DEVNULL,
                       env={**os.environ, 'ROS_DOMAIN_ID': str(ewb_domain)})
    assert r.returncode == 1, r.stdout + r.stderr
    assert '/nobody not yet reading' in r.stderr or '/nobody not yet writing' in r.stderr, \
        r.stderr
    assert 'transient-local' in r.stderr
    assert processes_on_domain(ewb_domain) == []


@pytest.mark.parametrize('fault', ['kill:controller@0.1', 'stop:controller@0.1+0.1',
                                   'lie:controller:+12@0.1'])
def test_faults_the_suite_cannot_apply_to_an_external_controller_are_refused(tmp_path, fault):
    r = subprocess.run([str(Path(sys.executable).parent / 'ewb-bringup'), '--controller',
                        'external', '--fault', fault, *ARGS, '--out', str(tmp_path / 'x')],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and fault in r.stderr and 'external' in r.stderr, r.stderr
    assert not (tmp_path / 'x').exists()
