"""``ewb-sim vehicle`` and the spec behind it: the artefacts, the refusals, the sweepable call."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from ewb_sim.cli import main
from ewb_vehicle.spec import VehicleSpec, VehicleSpecError, vehicle_metrics

BIN = Path(sys.executable).parent


def test_a_run_writes_metrics_trace_and_plot(tmp_path):
    out = tmp_path / 'dry'
    rc = main(['vehicle', '--surface', 'dry_asphalt', '--speed-kmh', '60', '--abs', 'rule',
               '--actuator', 'ideal', '--no-aero', '--no-rolling', '--mu', 'fl=0.3,rr=0.4',
               '--out', str(out)])
    assert rc == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['spec']['pad_mu'] == {'fl': 0.3, 'fr': 0.34, 'rl': 0.37, 'rr': 0.4}
    assert metrics['spec']['aero_drag'] is False
    assert metrics['stopped'] is True
    assert metrics['initial_speed_m_s'] == pytest.approx(60 / 3.6)
    assert metrics['ideal_distance_m'] < metrics['stopping_distance_m'] < \
        1.15 * metrics['ideal_distance_m']
    with open(out / 'trace.csv', newline='') as fh:
        rows = list(csv.DictReader(fh))
    assert {'t_s', 'vehicle_speed_m_s', 'wheel_speed_fl_rad_s', 'slip_rr', 'demand_rl_N',
            'clamp_force_fr_N', 'abs_phase_fl'} <= set(rows[0])
    assert float(rows[-1]['vehicle_speed_m_s']) <= 0.01
    assert float(rows[-1]['travel_m']) == pytest.approx(metrics['stopping_distance_m'])
    # The ideal corner: the clamp force is the demand one period later.
    assert float(rows[5]['clamp_force_fl_N']) == float(rows[4]['demand_fl_N'])
    assert (out / 'plot.png').stat().st_size > 10000


@pytest.mark.parametrize('args,message', [
    (['--surface', 'mud'], "--surface='mud': burckhardt has coefficients for"),
    (['--tyre', 'pacejka', '--surface', 'dry_concrete'], "--surface='dry_concrete': pacejka"),
    (['--mu', 'fl=0.9'], "--mu='fl=0.9': must lie in (0, 0.6]"),
    (['--mu', 'fx=0.3'], "--mu='fx=0.3': corner 'fx' is not one of fl, fr, rl, rr"),
    (['--eta', 'rr=0.2'], "--eta='rr=0.2': must lie in [0.585, 1]"),
    (['--pedal', 'step:70000'], "--pedal='step:70000': reaches 70000 N, above"),
    (['--pedal', 'ramp:3'], "--pedal='ramp:3'"),
    (['--speed-kmh', '-5'], '--speed-kmh=-5.0: must lie in (0, 300]'),
    (['--surface-change', '5:x:ice'], "X_M='x' is not a number"),
    (['--surface-change', 'up:5:ice'], "--surface-change='up': the side must be left"),
    (['--abs', 'esp'], "--abs='esp': expected one of off, rule, slip"),
    (['--controller', 'full-smc'], "--controller='full-smc': expected one of asmc, smc, pi"),
    (['--speed-kmh', 'fast'], "--speed-kmh='fast': expected a number"),
    (['--sensor-teeth', '4.5'], "--sensor-teeth='4.5': expected a whole number"),
])
def test_bad_options_are_one_line_exit_2_and_nothing_written(tmp_path, capsys, args,
                                                            message):
    out = tmp_path / 'never'
    with pytest.raises(SystemExit) as stop:
        main(['vehicle', *args, '--out', str(out)])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not out.exists()


def test_the_console_script_exits_2_on_a_bad_option(tmp_path):
    out = tmp_path / 'never'
    r = subprocess.run([str(BIN / 'ewb-sim'), 'vehicle', '--abs', 'rule', '--surface',
                        'gravel', '--out', str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ("ewb-sim: error: --surface='gravel': burckhardt has "
                                'coefficients for dry_asphalt, wet_asphalt, dry_concrete, '
                                'dry_cobblestone, wet_cobblestone, snow, ice')
    assert not out.exists()


def test_the_spec_is_frozen_validated_and_sweepable():
    spec = VehicleSpec(surface='wet_asphalt', actuator='ideal', speed_kmh=40.0,
                       abs='slip', aero_drag=False)
    with pytest.raises(AttributeError):
        spec.speed_kmh = 50.0       # type: ignore[misc]
    metrics = vehicle_metrics(spec)
    assert metrics['spec']['surface'] == 'wet_asphalt'
    assert metrics['longest_lock_s'] <= 0.1
    assert metrics == vehicle_metrics(spec)       # deterministic
    with pytest.raises(VehicleSpecError, match="--controller='full-smc'"):
        VehicleSpec(controller='full-smc')
    with pytest.raises(VehicleSpecError, match=r"--surface-change=.*'lava'"):
        VehicleSpec(surface_changes=((10.0, 'lava', None),))
