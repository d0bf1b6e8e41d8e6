"""The car through ROS (``ewb-bringup --vehicle``, lockstep): the vehicle node, the ABS node and
four unchanged controller nodes over real DDS equal ``ewb-sim vehicle`` with the same options
at every step, a corner fault mid-stop included; each corner is served as its plant node serves
it, and the ABS reads nothing but the wheel-speed sensors."""

from __future__ import annotations

import csv
import json
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ewb_plant.driver import DriverConfig
from ewb_testing import Run
from ros_support import BIN, ros_processes_of_this_session

pytestmark = pytest.mark.timeout(300)

CORNERS = ('fl', 'fr', 'rl', 'rr')
DRY = ['--speed-kmh', '40', '--abs', 'rule', '--no-aero', '--no-rolling']
SPLIT = ['--surface-left', 'dry_asphalt', '--surface-right', 'ice', '--speed-kmh', '50',
         '--abs', 'slip', '--max-time', '0.6']
KILL_S = 0.5
FAULT = ['--fault', f'fl/kill:controller@{KILL_S}']
#: What the brief asks to be equal (per corner where it has a corner).
COMPARED = ('vehicle_speed_m_s', 'travel_m', *(f'{q}_{c}_{u}' for c in CORNERS for q, u in (
    ('wheel_speed', 'rad_s'), ('wheel_speed_measured', 'rad_s'), ('clamp_force', 'N'),
    ('demand', 'N'), ('voltage', 'V'))))


def _bringup(out: Path, options: list[str], record: Path | None = None) -> Run:
    """A lockstep ``ewb-bringup --vehicle`` run that succeeded and whose every wait had what it
    awaited (a wait that gave up is the wall clock's path: the run would prove nothing)."""
    command = [str(BIN / 'ewb-bringup'), '--vehicle', *options, '--out', str(out),
               *(['--record', str(record)] if record else [])]
    r = subprocess.run(command, capture_output=True, text=True, timeout=240,
                       stdin=subprocess.DEVNULL)
    run = Run(out, r.returncode, r.stdout, r.stderr, command).check()
    assert run.given_up_waits() == []
    return run


def _offline(out: Path, options: list[str]) -> None:
    r = subprocess.run([str(BIN / 'ewb-sim'), 'vehicle', *options, '--out', str(out),
                        '--no-plot'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def _columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    return {name: np.array([r[i] for r in body]) for i, name in enumerate(header)}


def _assert_equal_runs(ros: Path, offline: Path) -> int:
    """Every column the same, the compared ones within 1e-9 relative at every step (they are
    the same floats: the same code on the same inputs); the number of periods."""
    a, b = _columns(ros / 'trace.csv'), _columns(offline / 'trace.csv')
    assert list(a) == list(b)
    n = len(b['t_s'])
    assert len(a['t_s']) == n
    for name in COMPARED:
        x, y = a[name].astype(float), b[name].astype(float)
        both = np.isfinite(y)
        assert np.array_equal(np.isfinite(x), both), name
        scale = np.maximum(np.abs(y[both]), 1e-6 * max(np.max(np.abs(y[both])), 1.0))
        assert np.max(np.abs(x[both] - y[both]) / scale) <= 1e-9, name
    for name in set(b) - set(COMPARED):        # the rest: the same text
        assert np.array_equal(a[name], b[name]), name
    m_ros = json.loads((ros / 'metrics.json').read_text())
    m_off = json.loads((offline / 'metrics.json').read_text())
    assert m_ros == m_off
    return n


def _graph_watch(stop: threading.Event, seen: dict[str, set[str]]) -> None:
    """The ABS node's subscriptions while it runs."""
    import rclpy
    node = rclpy.create_node(f'ewb_test_vehicle_graph_{time.monotonic_ns()}')
    try:
        while not stop.is_set():
            try:
                subs = node.get_subscriber_names_and_types_by_node('ewb_abs', '/')
            except Exception:  # noqa: BLE001 - the node is not (or no longer) there
                subs = []
            seen['abs'].update(name for name, _ in subs)
            time.sleep(0.1)
    finally:
        node.destroy_node()


@pytest.fixture(scope='module')
def dry_stop(ros, tmp_path_factory):
    out = tmp_path_factory.mktemp('vehicle_dry')
    stop, seen = threading.Event(), {'abs': set()}
    watcher = threading.Thread(target=_graph_watch, args=(stop, seen), daemon=True)
    watcher.start()
    try:
        _bringup(out / 'ros', [*DRY, '--record-all'], out / 'bag')
    finally:
        stop.set()
        watcher.join(5)
    _offline(out / 'sim', DRY)
    return out, seen


def test_a_lockstep_stop_equals_the_offline_stop_at_every_step(dry_stop):
    out, _ = dry_stop
    n = _assert_equal_runs(out / 'ros', out / 'sim')
    metrics = json.loads((out / 'ros' / 'metrics.json').read_text())
    assert metrics['stopped'] is True
    assert n == round(metrics['stopping_time_s'] / 1e-3) + 1 and n > 1000
    timing = json.loads((out / 'ros' / 'timing.json').read_text())
    assert timing['periods'] == n and timing['steps'] == n - 1
    assert timing['late'] == 0            # every period had every corner's answer


def test_each_corner_is_served_as_its_plant_node_serves_it(dry_stop):
    """Diagnostics under the corner plant's own name (hardware_id the corner), the controllers
    bound to it and to the ABS, the plant topics with the control QoS, the ABS reading the
    sensors' wheel speeds only."""
    out, seen = dry_stop
    from ewb_recorder.bag import bag_metadata, read_messages
    statuses = {}
    for topic, _, _, arr in read_messages(out / 'bag'):
        if topic == ifc.DIAGNOSTICS:
            for st in arr.status:
                statuses[st.name] = (st.hardware_id, {kv.key: kv.value for kv in st.values})
    for c in CORNERS:
        hardware, plant = statuses[f'/{c}/ewb_plant']
        assert hardware == c
        assert plant['command_source'] == f'/{c}/ewb_controller'
        assert int(plant['steps']) == int(statuses['/ewb_vehicle'][1]['steps'])
        assert int(plant['refused_voltage']) == int(plant['stale_voltage']) == 0
        _, controller = statuses[f'/{c}/ewb_controller']
        assert controller['encoder_source'] == f'/{c}/ewb_plant'
        assert controller['demand_source'] == '/ewb_abs'
        assert int(controller['refused_encoder']) == int(controller['refused_demand']) == 0
    topics = {t['topic_metadata']['name']: t['topic_metadata']
              for t in bag_metadata(out / 'bag')['topics_with_message_count']}
    for c in CORNERS:
        for rel in (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PAD_MU, ifc.PLANT_MOTOR):
            meta = topics[ifc.topic_in(c, rel)]
            assert meta['type'] == ifc.EWB_TOPICS[rel]
            offered = meta['offered_qos_profiles']
            assert [(q['reliability'], q['durability']) for q in offered] == \
                [('reliable', 'transient_local')]
    assert seen['abs'] == {ifc.WHEEL_SPEED}


def test_split_mu_with_slip_control_equals_the_offline_run(ros, tmp_path):
    _bringup(tmp_path / 'ros', SPLIT)
    _offline(tmp_path / 'sim', SPLIT)
    assert _assert_equal_runs(tmp_path / 'ros', tmp_path / 'sim') == 601
    assert ros_processes_of_this_session() == []


def test_a_controller_killed_mid_stop(ros, tmp_path):
    """fl's controller SIGKILLed at 0.5 s simulated (the vehicle held there): fl's driver
    releases at the last command + its timeout + a period, the other three keep braking, the
    car stops; the run equals ewb-sim vehicle --fault exactly, figures and all."""
    _bringup(tmp_path / 'ros', [*DRY, *FAULT])
    _offline(tmp_path / 'sim', [*DRY, *FAULT])
    _assert_equal_runs(tmp_path / 'ros', tmp_path / 'sim')
    figures = json.loads((tmp_path / 'ros' / 'faults.json').read_text())
    assert figures == json.loads((tmp_path / 'sim' / 'faults.json').read_text())
    released = KILL_S - 1e-3 + DriverConfig().command_timeout_s + 1e-3
    assert figures['onsets_s'] == {'fl/plant:command': pytest.approx(released, abs=1e-12)}
    assert figures['killed'] == ['fl/controller']
    assert figures['counts']['fl/plant']['failsafe_entries'] == 1
    assert all(figures['counts'][f'{c}/plant']['failsafe_entries'] == 0 for c in CORNERS[1:])
    offline = json.loads((tmp_path / 'sim' / 'metrics.json').read_text())
    assert figures['stop'] == {'stopping_distance_m': offline['stopping_distance_m'],
                               'stopping_time_s': offline['stopping_time_s'], 'stopped': True}
    trace = _columns(tmp_path / 'ros' / 'trace.csv')
    t = trace['t_s'].astype(float)
    done = t >= released + DriverConfig().failsafe_release_s + 0.05
    assert np.max(np.abs(trace['clamp_force_fl_N'].astype(float)[done])) < 100.0
    moving = done & (trace['vehicle_speed_m_s'].astype(float) > 1.0)
    for c in CORNERS[1:]:
        assert np.median(trace[f'clamp_force_{c}_N'].astype(float)[moving]) > 2000.0
    assert ros_processes_of_this_session() == []


@pytest.mark.parametrize('args,message', [
    (['--surface', 'mud'], "--surface='mud': burckhardt has coefficients for"),
    (['--actuator', 'ideal'], "--actuator='ideal': the nodes run EWB corners"),
    (['--fault', 'kill:plant@0.5'], 'not a vehicle corner fault'),
    (['--mu', 'fl=0.9'], "--mu='fl=0.9': must lie in (0, 0.6]")])
def test_bad_options_are_one_line_exit_2_and_nothing_started(tmp_path, args, message):
    out = tmp_path / 'never'
    r = subprocess.run([str(BIN / 'ewb-bringup'), '--vehicle', *args, '--out', str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ewb-bringup --vehicle: error: ') and \
        message in lines[0], lines
    assert not out.exists()


def _leaf_type(cls, path: str) -> str:
    """The type name of the field at Foxglove message path ``path`` (``a.b[2].c``) of ``cls``;
    AssertionError if a part is not a field, or indexes what is not a sequence."""
    kind = ''
    for part in path.split('.'):
        name, _, index = part.partition('[')
        assert cls is not None, f'{path}: {name} of a {kind}'
        types = cls.get_fields_and_field_types()
        assert name in types, f'{path}: no field {name} in {cls.__name__}'
        kind = types[name]
        if index:
            assert kind.startswith('sequence<') and index[:-1].isdigit(), path
            kind = kind[len('sequence<'):-1]
        pkg, slash, typ = kind.partition('/')
        cls = ifc.message_class_of_type(f'{pkg}/msg/{typ}') if slash else None
    return kind


def test_the_foxglove_layout_plots_what_a_vehicle_run_serves():
    """docs/foxglove_vehicle.json: every panel placed once, every series a number of a topic
    the live view serves in a vehicle run (``ewb-bringup --vehicle --live``), each wheel's
    series the joint of its corner."""
    from ewb_bringup.vehicle import recorded_topics
    from ewb_recorder.recorder_node import recorded_topics as resolved
    layout = json.loads((Path(__file__).parents[1] / 'docs' / 'foxglove_vehicle.json')
                        .read_text())
    served = set(resolved(','.join(CORNERS), recorded_topics(every=True)))

    def placed(node):
        return [node] if isinstance(node, str) else [*placed(node['first']),
                                                     *placed(node['second'])]
    panels = placed(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    series = 0
    for panel, cfg in layout['configById'].items():
        if panel.startswith('DiagnosticSummary!'):
            assert cfg['topicToRender'] == ifc.DIAGNOSTICS
            continue
        assert panel.startswith('Plot!') and cfg['paths'], panel
        for p in cfg['paths']:
            topic, _, field = p['value'].partition('.')
            assert topic in served, topic
            cls = ifc.message_class_of_type(ifc.EWB_TOPICS[ifc.relative_topic(topic)])
            assert _leaf_type(cls, field) == 'double', p['value']
            assert p['timestampMethod'] == 'headerStamp'      # simulated time in lockstep
            if topic in (ifc.WHEEL_SPEED, ifc.WHEEL_STATE):
                assert ifc.WHEEL_JOINTS[int(field.split('[')[1][:-1])] == f'wheel_{p["label"]}'
            elif topic.count('/') > 2 and not topic.startswith('/vehicle/'):
                assert p['label'].split()[0] == ifc.corner_of_topic(topic), p
            series += 1
    assert series == 2 + 4 + 8 + 4 + 4 + 2 + 4        # the panels in their order
