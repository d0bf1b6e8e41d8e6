"""``ewb-bag info`` and ``ewb-bag export`` as a user runs them (console scripts, no ROS nodes).

A lockstep bag's header stamps are the samples' simulated time, its receive times the wall
clock: ``info`` reports both, apart. ``export`` writes, beside one CSV per topic, each corner's
trace in the columns of ``trace.csv``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from ewb_msgs_py import cdr
from ewb_recorder.bag import BagWriter, read_raw, stamp_of_cdr, topic_types
from ewb_sim.io import OPTIONAL_COLUMNS, read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS
from ros_support import BIN

pytestmark = pytest.mark.timeout(180)

BAGS = Path(__file__).resolve().parents[1] / 'bags'
EPOCH_NS = 1_797_000_000 * 10 ** 9          # a wall clock in 2026
ALL_COLUMNS = TRACE_COLUMNS + OPTIONAL_COLUMNS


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
    # The wall-clock rate is whatever the host gave the run; simulated: 1 s at 1 kHz.
    assert f'{count / wall_s:9.1f} Hz' in row
    assert re.search(r'0\.000 to +1\.000 s +1000\.0 Hz', row), row


def _offline(tmp_path: Path, *args: str) -> np.ndarray:
    out = tmp_path / 'sim'
    r = run('ewb-sim', 'run', *args, '--out', str(out), '--no-plot')
    assert r.returncode == 0, r.stderr
    return read_trace_csv(out / 'trace.csv', ALL_COLUMNS)


def _assert_equal_traces(ros: np.ndarray, off: np.ndarray) -> None:
    assert ros.shape == off.shape
    for i, name in enumerate(ALL_COLUMNS):
        scale = np.maximum(np.abs(off[:, i]), 1e-6 * np.max(np.abs(off[:, i])))
        assert np.max(np.abs(ros[:, i] - off[:, i]) / scale) <= 1e-9, name


def test_export_writes_the_joined_trace_equal_to_the_offline_run(tmp_path):
    """The reference bag (lockstep, 1 kHz) exported: trace.csv with every trace column, equal
    to ``ewb-sim run`` of its scenario at every step - F_N-hat too, the law's own estimate
    in both."""
    out = tmp_path / 'csv'
    r = run('ewb-bag', 'export', str(BAGS / 'severe_step_mu0.6'), '--csv', str(out))
    assert r.returncode == 0, r.stderr
    with open(out / 'trace.csv') as fh:
        assert tuple(fh.readline().strip().split(',')) == ALL_COLUMNS
    assert (out / 'ewb__encoder.csv').is_file()              # the per-topic tables stay
    ros = read_trace_csv(out / 'trace.csv', ALL_COLUMNS)
    assert len(ros) == 1000 and not np.isnan(ros).any()
    assert 'trace.csv' in r.stdout
    _assert_equal_traces(ros, _offline(tmp_path, '--reference', 'step', '--mu', '0.6'))


def test_export_of_several_corners_writes_one_trace_per_corner(tmp_path):
    """The reference bag's corner recorded twice, as /fl and /rr: trace_fl.csv and
    trace_rr.csv (the names ewb-bringup gives them), each the corner's own."""
    src = BAGS / 'severe_step_mu0.6'
    types = topic_types(src)
    bag = tmp_path / 'car'
    with BagWriter(bag) as w:
        for topic, log_ns, data in read_raw(src):
            for ns in ('fl', 'rr'):
                name = topic if not topic.startswith('/ewb/') else f'/{ns}{topic}'
                if not w.has_topic(name):
                    w.add_topic(name, types[topic], [])
                if name != topic or ns == 'fl':
                    w.write(name, data, log_ns, stamp_of_cdr(data))
    out = tmp_path / 'csv'
    r = run('ewb-bag', 'export', str(bag), '--csv', str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.glob('trace*.csv')) == ['trace_fl.csv', 'trace_rr.csv']
    single = tmp_path / 'single'
    assert run('ewb-bag', 'export', str(src), '--csv', str(single)).returncode == 0
    one = read_trace_csv(single / 'trace.csv', ALL_COLUMNS)
    for corner in ('fl', 'rr'):
        assert np.array_equal(read_trace_csv(out / f'trace_{corner}.csv', ALL_COLUMNS), one)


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
