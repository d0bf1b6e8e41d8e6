"""``--out`` of the ewb-sim commands: a non-empty directory is refused unless ``--overwrite``,
which names what it replaced and what it left; a sweep's directory is resumed (no ROS)."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import pytest

from ewb_sim.spec import SpecError, out_dir_ok
from ros_support import BIN

pytestmark = pytest.mark.timeout(180)


def ewb_sim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / 'ewb-sim'), *args], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob('*')):
        h.update(str(p.relative_to(path)).encode() + (p.read_bytes() if p.is_file() else b''))
    return h.hexdigest()


@pytest.mark.parametrize('command', [
    ['run', '--duration', '0.05', '--no-plot'],
    ['bode', '--freqs', '2', '--mu', '0.35'],
    ['reproduce'],
    ['sweep', '--spec', '/nonexistent.yaml'],
])
def test_an_existing_non_empty_out_is_refused_and_left_alone(tmp_path, command):
    out = tmp_path / 'earlier'
    out.mkdir()
    (out / 'metrics.json').write_text('{"settling_time_s": 0.1}\n')
    (out / 'notes.txt').write_text('my notes\n')
    before = _digest(out)
    r = ewb_sim(*command, '--out', str(out))
    assert r.returncode == 2, r.stdout + r.stderr
    err = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and f"--out='{out}'" in err[0], r.stderr
    assert 'metrics.json, notes.txt' in err[0] and '--overwrite' in err[0]
    assert _digest(out) == before


def test_overwrite_writes_into_it_and_names_what_it_replaced_and_what_it_left(tmp_path):
    out = tmp_path / 'earlier'
    out.mkdir()
    (out / 'metrics.json').write_text('{}\n')
    (out / 'plot.png').write_bytes(b'an earlier plot')
    r = ewb_sim('run', '--duration', '0.05', '--no-plot', '--out', str(out), '--overwrite')
    assert r.returncode == 0, r.stderr
    assert json.loads((out / 'metrics.json').read_text())['settling_time_s'] is None
    assert (out / 'plot.png').read_bytes() == b'an earlier plot'
    assert (f'ewb-sim run: --overwrite: in {out}: replaced metrics.json; left from before: '
            'plot.png') in r.stderr


def test_an_empty_directory_is_written_without_overwrite(tmp_path):
    out = tmp_path / 'empty'
    out.mkdir()
    r = ewb_sim('run', '--duration', '0.05', '--no-plot', '--out', str(out))
    assert r.returncode == 0, r.stderr
    assert (out / 'trace.csv').is_file() and '--overwrite' not in r.stderr


def test_a_sweep_directory_is_resumed_and_any_other_refused(tmp_path):
    sweep = tmp_path / 'sweep'
    (sweep / 'chunks').mkdir(parents=True)
    (sweep / 'summary.json').write_text('{}\n')
    assert out_dir_ok(str(sweep), overwrite=False, resume_marker='chunks') == sweep
    other = tmp_path / 'run'
    other.mkdir()
    (other / 'trace.csv').write_text('t\n')
    with pytest.raises(SpecError, match='holds no chunks/ to resume'):
        out_dir_ok(str(other), overwrite=False, resume_marker='chunks')
    assert out_dir_ok(str(other), overwrite=True, resume_marker='chunks') == other
