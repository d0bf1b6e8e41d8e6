"""Four corner modules on one ROS graph: namespaces, names, crosstalk, one time base."""

from __future__ import annotations

import json
import subprocess
import threading
import time

from pathlib import Path

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS
from ros_support import BIN, NodeProcess, ros_processes_of_this_session

pytestmark = pytest.mark.timeout(400)

MU = {'fl': 0.6, 'fr': 0.6, 'rl': 0.3, 'rr': 0.3}
DURATION = '0.5'
ALLOWED_OUTSIDE = {'/diagnostics', '/clock', '/rosout', '/parameter_events'}


def _graph_watch(stop: threading.Event, topics: set[str], nodes: set[str]) -> None:
    import rclpy
    node = rclpy.create_node(f'ewb_test_graph_{time.monotonic_ns()}')
    try:
        while not stop.is_set():
            topics.update(name for name, _ in node.get_topic_names_and_types())
            nodes.update(f'{ns.rstrip("/")}/{n}' for n, ns in
                         node.get_node_names_and_namespaces())
            time.sleep(0.1)
    finally:
        node.destroy_node()


@pytest.fixture(scope='module')
def four_corners(ros, tmp_path_factory):
    out = tmp_path_factory.mktemp('corners')
    stop, topics, nodes = threading.Event(), set(), set()
    watcher = threading.Thread(target=_graph_watch, args=(stop, topics, nodes), daemon=True)
    watcher.start()
    try:
        r = subprocess.run([str(BIN / 'ewb-bringup'), '--mode', 'lockstep', '--corners',
                            'fl,fr,rl,rr', '--mu', ','.join(f'{c}={m}' for c, m in MU.items()),
                            '--duration', DURATION, '--out', str(out / 'ros'),
                            '--record', str(out / 'bag')],
                           capture_output=True, text=True, timeout=300,
                           stdin=subprocess.DEVNULL)
    finally:
        stop.set()
        watcher.join(5)
    return r, out, topics, nodes


def _equal_to_offline(out: Path, corner: str, mu: float, duration: str, steps: int,
                      extra: list[str] | None = None) -> None:
    sim = subprocess.run([str(BIN / 'ewb-sim'), 'run', '--mu', str(mu), '--duration', duration,
                          *(extra or []), '--out', str(out / f'sim_{corner}'), '--no-plot'],
                         capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0, sim.stderr
    ros = read_trace_csv(out / 'ros' / f'trace_{corner}.csv')
    off = read_trace_csv(out / f'sim_{corner}' / 'trace.csv')
    assert ros.shape == off.shape == (steps, len(TRACE_COLUMNS)), corner
    for name in ('demand_N', 'clamp_force_N', 'voltage_V', 'mu_hat', 'motor_angle_rad',
                 'mu_true'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(off[:, i]), 1e-6 * np.max(np.abs(off[:, i])))
        assert np.max(np.abs(ros[:, i] - off[:, i]) / scale) <= 1e-9, (corner, name)


def test_four_corners_each_equal_their_own_offline_run(four_corners):
    r, out, _, _ = four_corners
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    metrics = json.loads((out / 'ros' / 'metrics.json').read_text())
    assert set(metrics) == set(MU)                       # one block per corner
    for corner, mu in MU.items():
        _equal_to_offline(out, corner, mu, DURATION, 500)
        # No crosstalk: each corner estimated its own pad friction.
        assert abs(metrics[corner]['mu_hat_final'] - mu) < 0.01, corner
        m_off = json.loads((out / f'sim_{corner}' / 'metrics.json').read_text())
        assert metrics[corner]['mu_error_final'] == pytest.approx(m_off['mu_error_final'],
                                                                  rel=1e-9)


def test_a_fault_in_one_corner_stays_in_that_corner(ros, tmp_path):
    """One corner's controller stopped for 0.3 s of simulated time in a four-corner lockstep
    run: that corner equals its offline run of the same fault (released, then recovered), the
    other three their fault-free ones - the shared /clock stood still for them meanwhile, and
    nothing of the fault reached them. Each player also publishes its whole lookahead at once
    at the start (101 samples): a controller that read the demand 100 deep lost the oldest."""
    duration, fault = '1.5', 'stop:controller@0.6+0.3'
    r = subprocess.run([str(BIN / 'ewb-bringup'), '--mode', 'lockstep', '--corners',
                        'fl,fr,rl,rr', '--mu', ','.join(f'{c}={m}' for c, m in MU.items()),
                        '--duration', duration, '--fault', f'fl/{fault}', '--out',
                        str(tmp_path / 'ros')], capture_output=True, text=True, timeout=300,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    for corner, mu in MU.items():
        _equal_to_offline(tmp_path, corner, mu, duration, 1500,
                          ['--fault', fault] if corner == 'fl' else [])
    figures = json.loads((tmp_path / 'ros' / 'faults.json').read_text())
    assert figures['onsets_s'] == {'fl/plant:command': pytest.approx(0.61, abs=1e-9)}
    assert ros_processes_of_this_session() == []


def test_the_bag_reports_per_corner(four_corners):
    r, out, _, _ = four_corners
    assert r.returncode == 0
    m = subprocess.run([str(BIN / 'ewb-bag'), 'metrics', str(out / 'bag'), '--json'],
                       capture_output=True, text=True, timeout=120)
    assert m.returncode == 0, m.stderr
    assert json.loads(m.stdout) == json.loads((out / 'ros' / 'metrics.json').read_text())
    one = subprocess.run([str(BIN / 'ewb-bag'), 'metrics', str(out / 'bag'), '--json',
                          '--corner', 'rl'], capture_output=True, text=True, timeout=120)
    assert one.returncode == 0 and json.loads(one.stdout)['mu_true_final'] == 0.3


def test_every_node_has_its_own_name_and_every_topic_its_corner(four_corners):
    r, out, topics, nodes = four_corners
    assert r.returncode == 0
    from ewb_recorder.bag import read_messages
    names = {st.name for topic, _, _, arr in read_messages(out / 'bag')
             if topic == ifc.DIAGNOSTICS for st in arr.status}
    loop_nodes = {f'/{c}/ewb_{n}' for c in MU for n in ('plant', 'controller')}
    assert loop_nodes <= names                        # 8 nodes, 8 diagnostics names
    assert {f'/{c}/ewb_demand' for c in MU} <= names
    hardware = {st.hardware_id for topic, _, _, arr in read_messages(out / 'bag')
                if topic == ifc.DIAGNOSTICS for st in arr.status if st.name in loop_nodes}
    assert hardware == set(MU)                        # hardware_id: the corner
    outside = {t for t in topics if not any(t.startswith(f'/{c}/') for c in MU)}
    assert outside <= ALLOWED_OUTSIDE, sorted(outside - ALLOWED_OUTSIDE)
    assert any(t.startswith('/fl/ewb/') for t in topics)     # the watch saw the run
    assert loop_nodes <= nodes


def test_node_rename_renames_exactly_one_node(ros, tmp_path):
    import rclpy
    plant = NodeProcess('plant', 'ewb-plant', {'mode': 'lockstep'}, tmp_path,
                        ros_args=['-r', '__node:=fl_plant', '-r', '__ns:=/car'])
    node = rclpy.create_node('ewb_test_names')
    try:
        deadline = time.monotonic() + 30
        names: list[str] = []
        while time.monotonic() < deadline:
            names = [f'{ns.rstrip("/")}/{n}' for n, ns in node.get_node_names_and_namespaces()]
            if '/car/fl_plant' in names:
                break
            time.sleep(0.1)
        time.sleep(0.5)
        names = [f'{ns.rstrip("/")}/{n}' for n, ns in node.get_node_names_and_namespaces()]
        topics = {t for t, _ in node.get_topic_names_and_types()}
        services = {s for s, _ in node.get_service_names_and_types()}
    finally:
        node.destroy_node()
        code = plant.stop()
    assert names.count('/car/fl_plant') == 1, names
    assert not [n for n in names if 'plant' in n and n != '/car/fl_plant'], names
    # Topics are relative (the namespace moves them), services private (the name moves them).
    assert '/car/ewb/encoder' in topics and '/car/fl_plant/start' in services
    assert code == 0, plant.log()[-2000:]
    assert ros_processes_of_this_session() == []
