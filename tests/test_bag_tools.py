"""``ewb-bag info`` as a user runs it (console scripts, no ROS nodes).

A lockstep bag's header stamps are the samples' simulated time, its receive times the wall
clock: ``info`` reports both, apart.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from ewb_msgs_py import cdr
from ewb_recorder.bag import BagWriter, read_raw
from ros_support import BIN

pytestmark = pytest.mark.timeout(180)

BAGS = Path(__file__).resolve().parents[1] / 'bags'
EPOCH_NS = 1_797_000_000 * 10 ** 9          # a wall clock in 2026


def run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / argv[0]), *argv[1:]], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)


def _row(stdout: str, topic: str) -> str:
    return next(line for line in stdout.splitlines() if line.split()[:1] == [topic])


def _lockstep_bag(path: Path, samples: int, rate_hz: float, wall_s: float) -> None:
    """``samples`` encoder samples stamped k / rate (simulated time) and received evenly over
    ``wall_s`` of wall clock; three motor-voltage messages stamped by the wall clock (as a node
    that stamps with its own clock does)."""
    with BagWriter(path) as bag:
        bag.add_topic('/ewb/encoder', 'sensor_msgs/msg/JointState', [])
        bag.add_topic('/ewb/motor_voltage', 'geometry_msgs/msg/Vector3Stamped', [])
        for k in range(samples):
            stamp = round(k * 1e9 / rate_hz)
            log = EPOCH_NS + round(k * wall_s * 1e9 / (samples - 1))
            bag.write('/ewb/encoder', cdr.encode_encoder(stamp, 0.1 * k, 1.0), log, stamp)
            if k % (samples // 2) == 0:
                bag.write('/ewb/motor_voltage', cdr.encode_vector3(log - 10 ** 6, 1.0), log)


def test_info_reports_the_simulated_span_and_rate_beside_the_recording(tmp_path):
    """1.5 s simulated at 1 kHz, recorded in 2.6 s: the wall figures alone said 577 Hz."""
    bag = tmp_path / 'lockstep'
    _lockstep_bag(bag, samples=1501, rate_hz=1000.0, wall_s=2.6)
    r = run('ewb-bag', 'info', str(bag))
    assert r.returncode == 0, r.stderr
    assert 'recorded:  2.600 s of wall clock' in r.stdout
    assert 'simulated: 1.500 s of simulated time (header stamps 0.000 to 1.500 s)' in r.stdout
    assert 'samples:   1000.0 Hz in simulated time (/ewb/encoder stamps)' in r.stdout
    encoder = _row(r.stdout, '/ewb/encoder')
    assert f'{1501 / 2.6:9.1f} Hz' in encoder                 # recording: 577.3 Hz
    assert re.search(r'0\.000 to +1\.500 s +1000\.0 Hz', encoder), encoder
    # The wall-clock stamps of a node stamping with its own clock do not pass for sim time.
    voltage = _row(r.stdout, '/ewb/motor_voltage')
    assert '3 on the wall clock' in voltage and ' to ' not in voltage, voltage


def test_info_of_a_realtime_bag_says_its_stamps_are_the_wall_clock(tmp_path):
    bag = tmp_path / 'realtime'
    with BagWriter(bag) as w:
        w.add_topic('/ewb/encoder', 'sensor_msgs/msg/JointState', [])
        for k in range(500):
            stamp = EPOCH_NS + k * 2_000_000
            w.write('/ewb/encoder', cdr.encode_encoder(stamp, 0.0, 0.0), stamp + 300_000, stamp)
    r = run('ewb-bag', 'info', str(bag))
    assert r.returncode == 0, r.stderr
    assert 'simulated: none: every header stamp is on the wall clock' in r.stdout
    assert '500 on the wall clock (0.998 s, 500.0 Hz)' in _row(r.stdout, '/ewb/encoder')


def test_info_of_a_reference_bag_gives_its_1_khz_control_rate():
    bag = BAGS / 'severe_step_mu0.6'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    wall_s = meta['duration']['nanoseconds'] * 1e-9
    count = {t['topic_metadata']['name']: t['message_count']
             for t in meta['topics_with_message_count']}['/ewb/encoder']
    r = run('ewb-bag', 'info', str(bag))
    assert r.returncode == 0, r.stderr
    row = _row(r.stdout, '/ewb/encoder')
    # Recorded over several wall seconds (start-up included); simulated: 1 s at 1 kHz.
    assert f'{count / wall_s:9.1f} Hz' in row and wall_s > 2.0
    assert re.search(r'0\.000 to +1\.000 s +1000\.0 Hz', row), row


@pytest.mark.parametrize('with_estimate', [True, False])
def test_spooled_and_in_memory_traces_carry_f_n_hat_alike(tmp_path, with_estimate):
    """ewb-bringup spools its rows to disk, ewb-bag keeps them in memory: the same columns,
    F_N-hat among them when the bag has the controller's estimate topic (else none)."""
    from ewb_sim.trace import TraceAssembler
    memory, spooled = TraceAssembler(), TraceAssembler(spool_dir=tmp_path)
    for topic, _, data in read_raw(BAGS / 'severe_modified_mu0.2', log_time_order=False):
        if with_estimate or topic != '/ewb/clamp_force_estimate':
            memory.add(topic, data)
            spooled.add(topic, data)
    a, b = memory.traces()[''], spooled.traces()['']
    np.testing.assert_array_equal(a.columns(), b.columns())
    np.testing.assert_array_equal(a.energy_J, b.energy_J)
    if with_estimate:
        assert a.clamp_force_hat_N is not None and b.clamp_force_hat_N is not None
        np.testing.assert_array_equal(a.clamp_force_hat_N, b.clamp_force_hat_N)
        assert np.isfinite(a.clamp_force_hat_N).all()
    else:
        assert a.clamp_force_hat_N is None and b.clamp_force_hat_N is None
