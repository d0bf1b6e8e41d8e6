"""``ewb-sim`` as a user runs it: the console script in a subprocess."""

from __future__ import annotations

import csv
import json
import subprocess

import numpy as np
import pytest
import yaml

from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import METRIC_KEYS, TRACE_COLUMNS
from ewb_plant.model import full_model


def ewb_sim(bin_dir, *args, timeout=120):
    return subprocess.run([str(bin_dir / 'ewb-sim'), *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def test_run_writes_metrics_trace_and_plot(bin_dir, tmp_path):
    out = tmp_path / 'run'
    r = ewb_sim(bin_dir, 'run', '--mu', '0.6', '--duration', '0.5', '--out', str(out))
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    assert tuple(metrics) == METRIC_KEYS
    assert metrics['settling_time_s'] <= 0.25 and metrics['diverged'] is False
    with open(out / 'trace.csv') as fh:
        assert tuple(next(csv.reader(fh))) == (*TRACE_COLUMNS, 'clamp_force_hat_N')
    data = read_trace_csv(out / 'trace.csv')
    assert data.shape == (500, len(TRACE_COLUMNS))
    assert data[-1, TRACE_COLUMNS.index('mu_true')] == 0.6
    assert (out / 'plot.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert r.stdout.startswith('scenario: adaptive SMC') and 'settling time' in r.stdout


def test_open_loop_voltage_profile_reaches_the_models_dc_gain(bin_dir, tmp_path, params):
    profile = tmp_path / 'u.csv'
    profile.write_text('t,voltage_V\n0.0,0.0\n0.01,2.0\n')
    out = tmp_path / 'ol'
    r = ewb_sim(bin_dir, 'run', '--voltage-profile', str(profile), '--mu', '0.2',
                '--duration', '4.0', '--out', str(out), '--no-plot')
    assert r.returncode == 0, r.stderr
    data = read_trace_csv(out / 'trace.csv')
    u = data[:, TRACE_COLUMNS.index('voltage_V')]
    assert np.all(u[:10] == 0.0) and np.all(u[10:] == 2.0)
    # The open loop's slow pole at mu_p 0.2 is ~ -3.8 rad/s: 4 s is steady state.
    force = data[-1, TRACE_COLUMNS.index('clamp_force_N')]
    assert force == pytest.approx(full_model(params, 0.2).dc_gain() * 2.0, rel=1e-3)


BAD_OPTIONS = [
    (['--force', '-5'], '--force=-5.0'),
    (['--force', 'nan'], '--force=nan'),
    (['--force', '1e9'], '--force=1000000000.0'),
    (['--eta', '1.5'], '--eta=1.5'),
    (['--rate', '0'], '--rate=0.0'),
    (['--duration', 'inf'], '--duration=inf'),
    (['--mu', '-0.3'], 'pad_mu=-0.3'),
    (['--mu-profile', 'sine:0.35,0.1'], 'sine:0.35,0.1'),
    (['--mu-profile', 'csv:/nonexistent.csv'], '/nonexistent.csv'),
    (['--controller', 'lqr'], "'lqr'"),
    (['--force', 'abc'], "'abc'"),
    (['--supply-limit', '-12'], '--supply-limit=-12.0'),
]


@pytest.mark.parametrize('args, named', BAD_OPTIONS)
def test_bad_option_exits_2_names_it_and_writes_nothing(bin_dir, tmp_path, args, named):
    out = tmp_path / 'never'
    r = ewb_sim(bin_dir, 'run', *args, '--out', str(out))
    assert r.returncode == 2
    assert named in r.stderr
    assert not out.exists()


@pytest.mark.parametrize('field, value', [('axial_stiffness_N_m', -1.0),
                                          ('screw_efficiency', 'high'),
                                          ('wedge_angle_deg', 50.0)])
def test_bad_parameter_file_exits_2_names_field_and_value(bin_dir, tmp_path, params, field,
                                                          value):
    data = params.as_dict()
    data[field] = value
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / 'never'
    r = ewb_sim(bin_dir, 'run', '--params', str(path), '--out', str(out))
    assert r.returncode == 2
    assert field in r.stderr and str(value) in r.stderr
    assert not out.exists()


def test_bad_voltage_profile_is_refused(bin_dir, tmp_path):
    profile = tmp_path / 'u.csv'
    profile.write_text('t,voltage_V\n0.0,1.0\n0.1,nan\n')
    out = tmp_path / 'never'
    r = ewb_sim(bin_dir, 'run', '--voltage-profile', str(profile), '--out', str(out))
    assert r.returncode == 2 and 'line 3' in r.stderr and not out.exists()


def test_help_lists_every_option_and_metric(bin_dir):
    r = ewb_sim(bin_dir, 'run', '--help')
    for word in ('--controller', '--reference', '--force', '--mu', '--mu-profile', '--eta',
                 '--estimator', '--duration', '--rate', '--params', '--voltage-profile',
                 '--out', *METRIC_KEYS):
        assert word in r.stdout, word


def test_reproduce_writes_the_report_with_both_tables(bin_dir, tmp_path):
    out = tmp_path / 'rep'
    r = ewb_sim(bin_dir, 'reproduce', '--out', str(out), '--json', timeout=300)
    assert r.returncode == 0, r.stderr
    results = json.loads(r.stdout)
    report = (out / 'report.md').read_text()
    assert '## Table 1' in report and '## Table 2' in report
    for row in results['table1'] + results['table2']:
        assert f"| {row['mu_p']} |" in report
    assert '[reproduce]' in r.stderr                      # progress is shown
    for name in ('fig2', 'fig6', 'fig7', 'fig8_5kN', 'fig8_20kN', 'fig9', 'fig11', 'fig12',
                 'fig15', 'fig16'):
        assert (out / f'{name}.png').stat().st_size > 10_000, name
