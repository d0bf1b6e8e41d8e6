"""The vehicle's EWB corner through the nodes' cores (offline): the bare corner's stop bit for
bit, the options written as node parameters and read back, and a corner fault mid-stop with
the lockstep launcher's semantics - figures from the supervision's own rules."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ewb_plant.driver import DriverConfig
from ewb_sim.cli import main
from ewb_vehicle.corners import CornerLaw, EwbCorner
from ewb_vehicle.params import CORNERS
from ewb_vehicle.run import simulate_stop
from ewb_vehicle.spec import VehicleSpec, spec_from_parameters, vehicle_run
from ewb_vehicle.supervised import SupervisedCorner

PERIOD_S = 1e-3
COMMAND_TIMEOUT_S = DriverConfig().command_timeout_s
#: The fail-safe's release ramp (the driver's angle target runs to the released position).
RELEASE_S = DriverConfig().failsafe_release_s
FIELDS = ('speed_m_s', 'travel_m', 'wheel_speed_rad_s', 'wheel_speed_measured_rad_s',
          'demand_N', 'clamp_force_N', 'brake_torque_Nm', 'slip_hat', 'voltage_V')


def _stop_with(spec: VehicleSpec, corners):
    vehicle = spec.make_vehicle()
    return simulate_stop(vehicle, corners, spec.law(vehicle.params), spec.pedal,
                         spec.period_s, spec.max_time_s)


@pytest.mark.parametrize('options', [
    dict(abs='rule', speed_kmh=60.0),
    dict(abs='slip', speed_kmh=60.0, surface_left='dry_asphalt', surface_right='ice',
         max_time_s=0.8),
    dict(abs='rule', speed_kmh=50.0, controller='pi', max_time_s=0.8)])
def test_the_supervised_corner_is_the_bare_corner_bit_for_bit(options):
    """Without faults the plant and controller cores in lockstep step exactly what the bare
    corner (simulator, driver, law) steps: the docs' tables stand."""
    spec = VehicleSpec(aero_drag=False, rolling_resistance=False, **options)
    law = CornerLaw(spec.controller, spec.reference, spec.sliding_law)
    bare = _stop_with(spec, [EwbCorner(spec.ewb(), mu, eta, law, spec.period_s)
                             for mu, eta in zip(spec.pad_mu, spec.screw_efficiency)])
    supervised, corners = vehicle_run(spec)
    assert all(isinstance(c, SupervisedCorner) for c in corners)
    assert len(supervised) == len(bare) > 700
    for name in FIELDS:
        assert np.array_equal(getattr(supervised, name), getattr(bare, name),
                              equal_nan=True), name
    # Every period stepped was answered, and the last one too (as a lockstep run answers it).
    for c in corners:
        assert c.plant.counts['steps'] == len(bare) - 1
        assert c.controller.counts['answered'] == len(bare)
    assert np.all(np.isfinite(supervised.voltage_V[:-1])) and \
        np.all(np.isnan(supervised.voltage_V[-1]))


@pytest.mark.parametrize('spec', [
    VehicleSpec(),
    VehicleSpec(surface='wet_asphalt', surface_left='snow', speed_kmh=83.5, abs='slip',
                pedal='modified:25000,0.1', distribution='load', tyre='burckhardt',
                speed_term_s_m=0.025, controller='smc', sliding_law='paper',
                pad_mu=(0.31, 0.34, 0.37, 0.3), screw_efficiency=(0.6, 0.62, 0.7, 0.65),
                aero_drag=False, rolling_resistance=True, sensor_teeth=48, rate_hz=500.0,
                max_time_s=2.5, surface_changes=((15.0, 'ice', None), (20.5, 'snow', 'left')),
                faults=('fl/kill:controller@1.0', 'rr/loss:command:5%@0.2+0.3'),
                fault_seed=7)])
def test_the_options_read_back_from_the_nodes_parameters(spec):
    """The vehicle and ABS nodes read the launcher's parameters with the very code that reads
    ewb-sim vehicle's options: every field comes back, as text that nothing rounds."""
    params = spec.parameters()
    assert all(isinstance(v, str) for v in params.values())
    assert spec_from_parameters(params) == spec
    assert spec_from_parameters({}) == VehicleSpec()


@pytest.mark.parametrize('fault,message', [
    ('kill:plant@1', "'kill:plant@1': not a vehicle corner fault"),
    ('fl/drop:encoder@0.5+0.1', "'fl/drop:encoder@0.5+0.1': not a vehicle corner fault"),
    ('rogue-demand:1000@0.2+0.1', 'not a vehicle corner fault'),
    ('xx/kill:controller@1', "corner 'xx' is not one of fl, fr, rl, rr"),
    ('fl/kill:controller', 'no start time')])
def test_faults_the_vehicle_cannot_take_are_refused(tmp_path, capsys, fault, message):
    out = tmp_path / 'never'
    with pytest.raises(SystemExit) as stop:
        main(['vehicle', '--fault', fault, '--out', str(out)])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and '--fault' in lines[0] and message in lines[0], lines
    assert not out.exists()


def test_corner_faults_need_the_ewb(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(['vehicle', '--actuator', 'ideal', '--fault', 'fl/kill:controller@0.5',
              '--out', str(tmp_path / 'never')])
    assert stop.value.code == 2
    assert 'corner faults need --actuator ewb' in capsys.readouterr().err


KILL_S = 0.5


def test_a_controller_killed_mid_stop_releases_its_corner_and_the_car_still_stops(tmp_path):
    """fl's controller killed at 0.5 s of a 40 km/h stop: its driver's watchdog releases
    (fail-safe at the last command + the timeout + a period), fl's clamp force ramps to zero
    over the release, the other three brake on, and the car stops - longer than without the
    fault."""
    options = ['--speed-kmh', '40', '--no-aero', '--no-rolling', '--no-plot']
    assert main(['vehicle', *options, '--out', str(tmp_path / 'clean')]) == 0
    assert main(['vehicle', *options, '--fault', f'fl/kill:controller@{KILL_S}',
                 '--out', str(tmp_path / 'kill')]) == 0
    figures = json.loads((tmp_path / 'kill' / 'faults.json').read_text())
    clean = json.loads((tmp_path / 'clean' / 'metrics.json').read_text())
    killed = json.loads((tmp_path / 'kill' / 'metrics.json').read_text())
    released = KILL_S - PERIOD_S + COMMAND_TIMEOUT_S + PERIOD_S
    assert figures['onsets_s'] == {'fl/plant:command': pytest.approx(released, abs=1e-12)}
    assert figures['killed'] == ['fl/controller']
    assert 'fl/controller' not in figures['counts']
    assert figures['counts']['fl/plant']['failsafe_entries'] == 1
    steps = figures['counts']['fl/plant']['steps']
    assert figures['counts']['fl/plant']['failsafe_periods'] == \
        steps - round(released / PERIOD_S)
    for c in ('fr', 'rl', 'rr'):
        assert figures['counts'][f'{c}/plant']['failsafe_entries'] == 0
        assert figures['counts'][f'{c}/controller']['answered'] == steps + 1
    assert figures['stop']['stopped'] is True
    assert figures['stop']['stopping_distance_m'] == killed['stopping_distance_m']
    assert killed['stopping_distance_m'] > clean['stopping_distance_m'] + 0.3
    trace = np.genfromtxt(tmp_path / 'kill' / 'trace.csv', delimiter=',', names=True,
                          dtype=None, encoding=None)
    t = trace['t_s']
    # Released once the ramp is done and the driver's angle loop has settled (50 ms).
    after = t >= released + RELEASE_S + 0.05
    assert np.max(np.abs(trace['clamp_force_fl_N'][after])) < 100.0
    assert np.max(np.abs(trace['clamp_force_fl_N'][t >= released + 0.5 * RELEASE_S])) > 1000.0
    # The others keep braking: the ABS still modulates them, never near zero for long.
    moving = after & (trace['vehicle_speed_m_s'] > 1.0)
    for c in CORNERS[1:]:
        assert np.median(trace[f'clamp_force_{c}_N'][moving]) > 2000.0
