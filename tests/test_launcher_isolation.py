"""A node with no safety role that fails does not end the control run: the recorder's disk
fills up in the middle of a lockstep run (a small tmpfs), the loop runs to its end, the launcher
writes the outputs of what was recorded and exits 1 with one line saying the recording is
incomplete. What was recorded is the run: equal to the offline run, step for step."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from ewb_sim.metrics import TRACE_COLUMNS
from ewb_testing import TRACE_COLUMNS_COMPARED, bringup, offline

pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def small_disk(tmp_path):
    """1100 KiB: above the recorder's 1 MiB it needs to start, below a 6 s run's bag."""
    if os.geteuid() != 0 or not shutil.which('mount'):
        pytest.skip('needs root to mount a tmpfs')
    disk = tmp_path / 'disk'
    disk.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1100k', 'tmpfs', str(disk)],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f'cannot mount a tmpfs: {r.stderr.strip()}')
    yield disk
    subprocess.run(['umount', str(disk)], capture_output=True)


def test_a_full_disk_ends_the_recording_not_the_run(tmp_path, small_disk, ewb_domain):
    args = ('--mu', '0.35', '--force', '20000', '--duration', '6')
    ros = bringup(tmp_path / 'ros', *args, '--record', str(small_disk / 'bag'),
                  domain=ewb_domain)
    assert ros.returncode == 1, ros.stderr
    incomplete = [line for line in ros.stderr.splitlines() if 'recording is incomplete' in line]
    assert len(incomplete) == 1 and 'ewb-bag repair' in incomplete[0], ros.stderr
    # The run went on to its end: the plant finished every period.
    timing = (ros.out / 'timing.json').read_text()
    assert '"steps": 6000' in timing, timing
    # What was recorded: a good part of the run, and exactly the offline run there.
    rows = ros.trace
    assert 1000 < len(rows) < 6000
    off = offline(tmp_path / 'off', *args).check().trace[:len(rows)]
    for name in TRACE_COLUMNS_COMPARED:
        i = TRACE_COLUMNS.index(name)
        np.testing.assert_allclose(rows[:, i], off[:, i], rtol=1e-9, atol=1e-9 * np.max(
            np.abs(off[:, i])))
    assert (ros.out / 'metrics.json').is_file()
