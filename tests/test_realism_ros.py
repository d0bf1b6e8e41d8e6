"""The realistic actuator through the ROS nodes: the plant node exposes
every effect as a parameter, publishes the measured supply, and a lockstep run with effects on
is still equal to ``ewb-sim run`` at every step."""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest

from ewb_msgs_py import interface as ifc
from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS
from ros_support import BIN, NodeProcess, Probe, ros_processes_of_this_session

pytestmark = pytest.mark.timeout(300)

EFFECTS = {
    'quantised encoder': ['--set', 'encoder_counts_per_rev=1024'],
    'delay, noise, filtered rate': ['--set', 'encoder_counts_per_rev=4096',
                                    '--set', 'measurement_delay_periods=2',
                                    '--set', 'encoder_noise_rad=0.002',
                                    '--set', 'encoder_rate_filter_hz=300'],
    'weak supply, current limit, contact': ['--set', 'supply_emf_V=10.5',
                                            '--set', 'supply_resistance_ohm=0.03',
                                            '--set', 'motor_current_limit_A=40',
                                            '--set', 'pad_contact=true',
                                            '--set', 'pad_gap_m=1e-5'],
}


@pytest.mark.parametrize('effects', list(EFFECTS))
def test_lockstep_with_effects_equals_the_offline_run(tmp_path, effects):
    args = [*EFFECTS[effects], '--mu', '0.5', '--duration', '0.4']
    r = subprocess.run([str(BIN / 'ewb-bringup'), *args, '--out', str(tmp_path / 'ros')],
                       capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    sim = subprocess.run([str(BIN / 'ewb-sim'), 'run', *args, '--out', str(tmp_path / 'sim'),
                          '--no-plot'], capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0, sim.stderr
    ros = read_trace_csv(tmp_path / 'ros' / 'trace.csv')
    off = read_trace_csv(tmp_path / 'sim' / 'trace.csv')
    assert ros.shape == off.shape == (400, len(TRACE_COLUMNS))
    # The ROS trace holds what the encoder published, the offline one the true state: compare
    # what both hold alike.
    for name in ('clamp_force_N', 'voltage_V', 'mu_hat', 'current_A', 'mu_true'):
        i = TRACE_COLUMNS.index(name)
        scale = np.maximum(np.abs(off[:, i]), 1e-6 * np.max(np.abs(off[:, i])))
        assert np.max(np.abs(ros[:, i] - off[:, i]) / scale) <= 1e-9, (effects, name)
    assert ros_processes_of_this_session() == []


def test_the_plant_node_exposes_the_effects_and_publishes_the_supply(ros, tmp_path):
    """-p encoder_counts_per_rev and a supply model: quantised angles on ewb/encoder, the
    measured supply on ewb/supply_voltage, and the effects named in the log."""
    probe = Probe((ifc.ENCODER, ifc.SUPPLY_VOLTAGE, ifc.PLANT_MOTOR))
    pub = probe.publisher(ifc.MOTOR_VOLTAGE)    # the plant starts once a controller is there
    counts = 512
    steps = 300
    # Lockstep at 200 Hz: the plant waits for this probe's answer to every sample, so what it
    # applied is known exactly whatever the host does meanwhile.
    plant = NodeProcess('plant', 'ewb-plant', {'mode': 'lockstep', 'rate_hz': 200.0,
                                                'duration_s': steps / 200.0,
                                                'encoder_counts_per_rev': counts,
                                                'supply_emf_V': 11.0,
                                                'supply_resistance_ohm': 0.05,
                                                'command_source': ''}, tmp_path)
    # Drive it open loop with a constant 6 V answer to every sample (the probe is the
    # controller here: command_source '' binds the first writer).
    from ewb_msgs_py import cdr
    enc = cdr.Vector3Writer(probe.node.get_fully_qualified_name())
    answered: set[int] = set()
    try:
        while plant.alive():
            with probe._lock:
                stamps = [cdr.decode_encoder(b)[0] for _, b in probe.raw[ifc.ENCODER]]
            for t_ns in stamps:
                if t_ns not in answered:
                    answered.add(t_ns)
                    pub.publish(enc(t_ns, 6.0))
            time.sleep(0.001)
        log = plant.log()
    finally:
        code = plant.stop()
        probe.close()
    assert code == 0, plant.log()[-1500:]
    step = 2 * math.pi / counts
    angles = np.array([m.position[0] for _, m in probe.messages(ifc.ENCODER) if m.position])
    assert np.ptp(angles) > 10 * step                       # it moved
    assert np.allclose(angles / step, np.round(angles / step), atol=1e-9)
    # The bus from the bridge's power balance U = (E + sqrt(E^2 - 4 R u i)) / 2 at the end of
    # the step (its last sub-step's u, the end current i): it sags while the motor draws power
    # and rises while it regenerates (the over-force guard's release). ewb/plant/motor carries
    # the step's *mean* applied u, the last sub-step's unless the bridge limited one (|u|
    # reaching E -/+ R i, as in a fast release; a limit only lowers |u|): exact in every step
    # that applied this probe's 6 V.
    supply = {ifc.stamp_to_ns(m.header.stamp): m.vector.x
              for _, m in probe.messages(ifc.SUPPLY_VOLTAGE)}
    motor = {ifc.stamp_to_ns(m.header.stamp): (m.vector.y, m.vector.x)
             for _, m in probe.messages(ifc.PLANT_MOTOR)}
    both = sorted(set(supply) & set(motor))
    assert len(both) == steps + 1, len(both)           # t = 0 to duration_s, both ends
    bus = np.array([supply[k] for k in both])
    u = np.array([motor[k][0] for k in both])
    power = u * np.array([motor[k][1] for k in both])                   # u i, W
    expected = 0.5 * (11.0 + np.sqrt(np.maximum(11.0 ** 2 - 4 * 0.05 * power, 0.0)))
    free = u == 6.0
    # Open loop the force soon reaches the driver's over-force guard, which takes over.
    assert np.sum(free) >= 40, np.sum(free)
    bad = np.flatnonzero(free & ~np.isclose(bus, expected, rtol=0, atol=1e-9))
    assert not len(bad), [(both[k], bus[k], expected[k], motor[both[k]]) for k in bad[:5]]
    assert np.all(bus[power >= 0] <= 11.0) and np.min(bus) < 11.0 - 0.1   # sags under load
    assert 'encoder_counts_per_rev' in log
