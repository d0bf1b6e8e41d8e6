"""Bad files, for every CLI and node that reads one.

Each case asserts the exit code, that stderr is one line naming the file and the reason (never
a traceback), and that the input is byte-for-byte what it was.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from ros_support import BIN

pytestmark = pytest.mark.timeout(120)


def digest(path: Path) -> str:
    if path.is_dir():
        h = hashlib.sha256()
        for p in sorted(path.rglob('*')):
            h.update(str(p.relative_to(path)).encode())
            if p.is_file():
                h.update(p.read_bytes())
        return h.hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else 'absent'


def run(argv: list[str], timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def one_line(r: subprocess.CompletedProcess, *names: str) -> None:
    err = [line for line in r.stderr.splitlines() if line.strip()]
    assert 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert len(err) == 1, r.stderr[-2000:]
    for name in names:
        assert name in err[0], (name, err[0])


# -- input files --------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('bad')
    out = {'missing': d / 'missing.yaml', 'directory': d / 'adir', 'binary': d / 'binary.bin',
           'empty': d / 'empty.txt', 'bad_yaml': d / 'bad.yaml', 'list_yaml': d / 'list.yaml',
           'big_field': d / 'big.csv', 'nan_row': d / 'nan.csv', 'no_columns': d / 'cols.csv',
           'unordered': d / 'unordered.csv'}
    out['directory'].mkdir()
    out['binary'].write_bytes(bytes(range(256)) * 12)
    out['empty'].write_bytes(b'')
    out['bad_yaml'].write_text('wedge_angle_deg: [20\n')
    out['list_yaml'].write_text('- 1\n- 2\n')
    out['big_field'].write_text('t,pad_mu,voltage_V,clamp_force_N\n0,' + 'x' * 140_000 + ',0,0\n')
    out['nan_row'].write_text('t,pad_mu,voltage_V,clamp_force_N\n0,0.3,1,100\n0.1,nan,nan,nan\n')
    out['no_columns'].write_text('time,value\n0,1\n')
    out['unordered'].write_text('t,pad_mu,voltage_V,clamp_force_N\n0.1,0.3,1,1\n0,0.3,1,1\n')
    return out


PARAM_FILES = ('missing', 'directory', 'binary', 'empty', 'bad_yaml', 'list_yaml')
TABLE_FILES = ('missing', 'directory', 'binary', 'empty', 'big_field', 'nan_row', 'no_columns',
               'unordered')


@pytest.mark.parametrize('case', PARAM_FILES)
def test_sim_refuses_a_bad_parameter_file(files, tmp_path, case):
    path = files[case]
    before = digest(path)
    r = run([str(BIN / 'ewb-sim'), 'run', '--params', str(path), '--out', str(tmp_path / 'o')])
    assert r.returncode == 2
    one_line(r, str(path))
    assert digest(path) == before and not (tmp_path / 'o').exists()


@pytest.mark.parametrize('option,case', [(o, c) for o in ('--mu-profile', '--voltage-profile')
                                         for c in TABLE_FILES])
def test_sim_refuses_a_bad_profile_table(files, tmp_path, option, case):
    path = files[case]
    before = digest(path)
    value = f'csv:{path}' if option == '--mu-profile' else str(path)
    r = run([str(BIN / 'ewb-sim'), 'run', option, value, '--out', str(tmp_path / 'o')])
    assert r.returncode == 2
    one_line(r, str(path))
    assert digest(path) == before and not (tmp_path / 'o').exists()


@pytest.mark.parametrize('node,param', [('ewb-plant', 'params_file'),
                                        ('ewb-controller', 'params_file'),
                                        ('ewb-plant', 'pad_mu'), ('ewb-demand', 'profile')])
@pytest.mark.parametrize('case', ('missing', 'directory', 'binary', 'big_field', 'nan_row'))
def test_nodes_refuse_a_bad_file_at_start(files, node, param, case):
    path = files[case]
    if param == 'params_file' and case in ('big_field', 'nan_row'):
        pytest.skip('a CSV is no parameter file: covered by the YAML cases')
    before = digest(path)
    value = str(path) if param == 'params_file' else f'csv:{path}'
    r = run([str(BIN / node), '--ros-args', '-p', f'{param}:={value}'])
    assert r.returncode == 2
    one_line(r, str(path), 'refused to start')
    assert digest(path) == before


def test_bringup_refuses_a_bad_parameter_file_before_starting_anything(files, tmp_path):
    r = run([str(BIN / 'ewb-bringup'), '--params', str(files['binary']),
             '--out', str(tmp_path / 'o')])
    assert r.returncode == 2
    one_line(r, str(files['binary']))
    assert not (tmp_path / 'o').exists()


# -- bags ---------------------------------------------------------------------------------------
REFERENCE = Path(__file__).resolve().parents[1] / 'bags' / 'severe_step_mu0.6'


def _bag(tmp_path: Path, name: str) -> Path:
    bag = tmp_path / name
    shutil.copytree(REFERENCE, bag)
    return bag


def _foreign(tmp_path: Path) -> Path:
    """A rosbag2 bag whose /ewb/encoder is a std_msgs/String (someone else's topic)."""
    from mcap.writer import Writer
    from ewb_recorder.bag import message_definition, write_metadata
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    bag = tmp_path / 'foreign'
    bag.mkdir()
    text, type_hash = message_definition('std_msgs/msg/String')
    with open(bag / 'ewb_0.mcap', 'wb') as fh:
        w = Writer(fh)
        w.start(profile='ros2', library='test')
        sid = w.register_schema('std_msgs/msg/String', 'ros2msg', text.encode())
        cid = w.register_channel('/ewb/encoder', 'cdr', sid, {})
        for k in range(5):
            w.add_message(cid, log_time=k, publish_time=k,
                          data=serialize_message(String(data=f'not an encoder {k}')))
        w.finish()
    write_metadata(bag, [('/ewb/encoder', 'std_msgs/msg/String', [], type_hash, 5)], 0, 4)
    return bag


def _damage(bag: Path, how: str) -> Path:
    mcap = bag / 'ewb_0.mcap'
    if how == 'truncated':
        data = mcap.read_bytes()
        mcap.write_bytes(data[:len(data) // 2])
    elif how == 'no_footer':
        data = mcap.read_bytes()
        mcap.write_bytes(data[:len(data) - 32])     # the footer record and the closing magic
    elif how == 'zero_byte':
        mcap.write_bytes(b'')
    elif how == 'garbage_metadata':
        (bag / 'metadata.yaml').write_bytes(bytes(range(256)))
    elif how == 'invalid_metadata':
        (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    elif how == 'no_metadata':
        (bag / 'metadata.yaml').unlink()
    return bag


BAG_DAMAGE = ('truncated', 'zero_byte', 'garbage_metadata', 'invalid_metadata')


@pytest.mark.parametrize('how', BAG_DAMAGE)
@pytest.mark.parametrize('command', ('info', 'metrics', 'export', 'plot'))
def test_bag_tools_refuse_a_damaged_bag(tmp_path, how, command):
    bag = _damage(_bag(tmp_path, 'bag'), how)
    before = digest(bag)
    extra = {'export': ['--csv', str(tmp_path / 'csv')], 'plot': ['-o', str(tmp_path / 'p.png')]}
    r = run([str(BIN / 'ewb-bag'), command, str(bag), *extra.get(command, [])])
    assert r.returncode == 1, r.stdout[-500:] + r.stderr[-500:]
    one_line(r, str(bag))
    assert digest(bag) == before


@pytest.mark.parametrize('command', ('metrics', 'export', 'plot'))
def test_bag_tools_refuse_a_foreign_bag(tmp_path, command):
    bag = _foreign(tmp_path)
    before = digest(bag)
    extra = {'export': ['--csv', str(tmp_path / 'csv')], 'plot': ['-o', str(tmp_path / 'p.png')]}
    r = run([str(BIN / 'ewb-bag'), command, str(bag), *extra.get(command, [])])
    if command == 'export':
        # Exporting someone else's topic is fine: it is a valid bag of a type we can read.
        assert r.returncode == 0, r.stderr
    else:
        assert r.returncode == 1
        one_line(r, str(bag), 'std_msgs/msg/String')
    assert digest(bag) == before


@pytest.mark.parametrize('path', ('missing', 'file', 'empty_dir'))
def test_bag_tools_refuse_what_is_no_bag(tmp_path, path):
    target = tmp_path / path
    if path == 'file':
        target.write_text('x')
    elif path == 'empty_dir':
        target.mkdir()
    for command in ('info', 'metrics', 'repair'):
        r = run([str(BIN / 'ewb-bag'), command, str(target)])
        assert r.returncode in (1, 2), (command, r.stderr)
        one_line(r, str(target))


def test_repair_leaves_an_intact_bag_alone(tmp_path):
    bag = _bag(tmp_path, 'intact')
    before = digest(bag)
    r = run([str(BIN / 'ewb-bag'), 'repair', str(bag)])
    assert r.returncode == 0, r.stderr
    assert 'intact' in r.stdout and 'nothing to repair' in r.stdout
    assert digest(bag) == before


def test_repair_keeps_every_damaged_file_and_reports_recovery(tmp_path):
    bag = _damage(_bag(tmp_path, 'bag'), 'truncated')
    (bag / 'metadata.yaml').unlink()
    damaged_bytes = (bag / 'ewb_0.mcap').read_bytes()
    r = run([str(BIN / 'ewb-bag'), 'repair', str(bag)])
    assert r.returncode == 0, r.stderr
    assert (bag / 'ewb_0.mcap.damaged').read_bytes() == damaged_bytes
    assert int(r.stdout.split('recovered ')[1].split()[0]) > 0
    # Damage it again (its end cut off: the repaired file is one chunk, which a cut in half
    # would leave nothing of) and repair again: the first .damaged is never overwritten.
    _damage(bag, 'no_footer')
    second = (bag / 'ewb_0.mcap').read_bytes()
    r2 = run([str(BIN / 'ewb-bag'), 'repair', str(bag)])
    assert r2.returncode == 0, r2.stderr
    assert (bag / 'ewb_0.mcap.damaged').read_bytes() == damaged_bytes
    kept = sorted(p.name for p in bag.iterdir() if '.damaged' in p.name)
    assert len(kept) == 2, kept
    assert any((bag / k).read_bytes() == second for k in kept)
    info = run([str(BIN / 'ewb-bag'), 'info', str(bag)])
    assert info.returncode == 0, info.stderr


def test_repair_of_a_zero_byte_file_recovers_nothing_and_says_so(tmp_path):
    bag = _damage(_bag(tmp_path, 'bag'), 'zero_byte')
    r = run([str(BIN / 'ewb-bag'), 'repair', str(bag)])
    assert r.returncode == 1
    one_line(r, str(bag), 'nothing')
    assert (bag / 'ewb_0.mcap').read_bytes() == b''        # the input is never changed


def test_bad_files_never_changed_by_metrics_on_the_reference_bags(tmp_path):
    """And the good case: the tools work on an intact bag and change nothing."""
    bag = _bag(tmp_path, 'ok')
    before = digest(bag)
    for command in ('info', 'metrics'):
        r = run([str(BIN / 'ewb-bag'), command, str(bag)])
        assert r.returncode == 0, r.stderr
    assert digest(bag) == before
    assert os.access(bag / 'metadata.yaml', os.R_OK)
