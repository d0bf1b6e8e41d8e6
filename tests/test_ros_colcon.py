"""colcon build of the repository and `ros2 run`-style start of every node.

ros2cli is not installable here; `ros2 run PKG EXE` is resolved the way it does it: the package
prefix from the ament index on AMENT_PREFIX_PATH, then ``<prefix>/lib/<pkg>/<exe>``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ewb_msgs_py import interface as ifc
from ros_support import BIN, NodeProcess, Probe, ros_processes_of_this_session

pytestmark = pytest.mark.timeout(300)

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = {'ewb_plant': ('plant', 'ewb-plant'),
               'ewb_bringup': ('bringup', 'clock', 'ewb-bringup', 'ewb-clock'),
               'ewb_sim': ('sim', 'ewb-sim'),
               'ewb_controller': ('controller', 'demand', 'ewb-controller',
                                  'ewb-demand'),
               'ewb_recorder': ('recorder', 'bag', 'ewb-recorder', 'ewb-bag')}
PACKAGES = ('ewb_msgs_py', 'ewb_runtime', 'ewb_plant', 'ewb_controller', 'ewb_vehicle',
            'ewb_sim', 'ewb_recorder', 'ewb_bringup')


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    work = tmp_path_factory.mktemp('colcon')
    files = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO, capture_output=True,
                           check=True).stdout.decode().split('\0')
    src = work / 'src'
    for f in filter(None, files):
        if f.split('/')[0] in PACKAGES:
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, src / f)
    env = dict(os.environ, PATH=f'{BIN}:{os.environ["PATH"]}')
    r = subprocess.run([str(BIN / 'colcon'), 'build', '--base-paths', str(src)], cwd=work,
                       capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f'{len(PACKAGES)} packages finished' in r.stdout
    return work / 'install'


def ros_env(install: Path) -> dict[str, str]:
    prefixes = sorted(str(p) for p in install.iterdir() if (p / 'share').is_dir())
    site = [str(next((Path(p) / 'lib').glob('python3*/site-packages'))) for p in prefixes]
    return {'AMENT_PREFIX_PATH': os.pathsep.join(prefixes),
            'PYTHONPATH': os.pathsep.join(site + [os.environ.get('PYTHONPATH', '')])}


def ros2_run_path(install: Path, package: str, executable: str) -> Path:
    code = ('import sys; from ament_index_python.packages import get_package_prefix; '
            f'print(get_package_prefix({package!r}))')
    prefix = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            env=dict(os.environ, **ros_env(install)), check=True).stdout.strip()
    return Path(prefix) / 'lib' / package / executable


def test_every_executable_is_where_ros2_run_looks(colcon_install):
    for package, exes in EXECUTABLES.items():
        for exe in exes:
            path = ros2_run_path(colcon_install, package, exe)
            assert path.is_file() and os.access(path, os.X_OK), path
            assert path.is_relative_to(colcon_install)
    for package in PACKAGES:
        assert (colcon_install / package / 'share' / package / 'package.xml').is_file()
    assert (colcon_install / 'ewb_plant' / 'share' / 'ewb_plant' / 'config' /
            'ewb_nominal.yaml').is_file()
    assert (colcon_install / 'ewb_vehicle' / 'share' / 'ewb_vehicle' / 'config' /
            'midsize_car.yaml').is_file()
    code = ('import ewb_plant, ewb_controller, ewb_msgs_py, ewb_recorder, ewb_runtime, ewb_sim, '
            'ewb_bringup, ewb_vehicle; '
            'print(ewb_plant.__file__, ewb_recorder.__file__)')
    where = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                           env=dict(os.environ, **ros_env(colcon_install)), check=True)
    assert str(colcon_install) in where.stdout


def test_installed_nodes_start_and_answer_on_their_topics(colcon_install, ros, tmp_path):
    env = ros_env(colcon_install)
    probe = Probe((ifc.ENCODER, ifc.MOTOR_VOLTAGE, ifc.CLAMP_FORCE_DEMAND, ifc.DIAGNOSTICS,
                   ifc.PAD_MU_ESTIMATE))
    nodes = [NodeProcess(name, '', params, tmp_path, extra_env=env,
                         argv0=str(ros2_run_path(colcon_install, pkg, name)))
             for name, pkg, params in (
                 ('plant', 'ewb_plant', {'mode': 'lockstep', 'duration_s': 0.5}),
                 ('controller', 'ewb_controller', {'mode': 'lockstep'}),
                 ('demand', 'ewb_controller', {'mode': 'lockstep', 'profile': 'step:10000'}))]
    try:
        probe.wait_for(lambda: probe.count(ifc.ENCODER) >= 501, 90, 'the installed loop')
        probe.wait_for(lambda: probe.count(ifc.MOTOR_VOLTAGE) >= 500, 30, 'the voltages')
        # In lockstep the controller answers a sample only once its demand has arrived, so 500
        # answers prove 500 demands; the probe may have matched the player late (it then gets
        # the transient-local history only).
        # (found at its first periodic announcement at worst: 3 s here)
        probe.wait_for(lambda: probe.count(ifc.CLAMP_FORCE_DEMAND) >= 1, 30,
                       "the player's demand")
        names = {st.name for _, arr in probe.messages(ifc.DIAGNOSTICS) for st in arr.status}
        probe.wait_for(lambda: {'/ewb_plant', '/ewb_controller', '/ewb_demand'} <= {
            st.name for _, arr in probe.messages(ifc.DIAGNOSTICS) for st in arr.status}, 10,
            f'diagnostics of every node (so far {names})')
    finally:
        codes = {n.name: n.stop() for n in nodes}
        probe.close()
    assert codes == {'plant': 0, 'controller': 0, 'demand': 0}, [n.log()[-1500:] for n in nodes]
    r = subprocess.run([str(ros2_run_path(colcon_install, 'ewb_bringup', 'bringup')),
                        '--help'], capture_output=True, text=True, env=dict(os.environ, **env))
    assert r.returncode == 0 and '--mode' in r.stdout
    assert ros_processes_of_this_session() == []
