"""``ewb-sim sweep --vehicle``: a small campaign of stops on Dask, each row the single
``ewb-sim vehicle`` run of its rerun command, seeded draws, resume, and bad options refused."""

from __future__ import annotations

import contextlib
import io
import json
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ewb_sim.cli import build_parser, main as ewb_sim_main
from ewb_sim.vehicle_sweep import (ACCEPTANCE, DISTRIBUTION_METRICS, DRAWN_COLUMNS,
                                   _with_acceptance, flat_metrics, vehicle_sweep_from_args)

# Two draws of the corners on two surfaces at 30 km/h: four stops, two per Dask task.
CAMPAIGN = ['--vehicle', '--surfaces', 'dry_asphalt,wet_asphalt', '--speeds-kmh', '30',
            '--samples', '2', '--seed', '7', '--mu-spread', '0.3:0.42', '--eta-spread',
            '0.6:0.7', '--abs', 'rule', '--chunk', '2']


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    """The campaign run once on an embedded cluster of two workers (in this process: the
    console script is this same function)."""
    out = tmp_path_factory.mktemp('vsweep') / 'campaign'
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert ewb_sim_main(['sweep', *CAMPAIGN, '--out', str(out), '--workers', '2']) == 0
    return out, printed.getvalue()


def _table(out: Path) -> dict:
    return pq.read_table(out / 'results.parquet').to_pydict()


def _chunks(out: Path) -> list[Path]:
    return sorted((out / 'chunks').glob('*/*.parquet'))


def test_each_row_is_the_ewb_sim_vehicle_run_of_its_rerun_command(campaign, tmp_path):
    out, printed = campaign
    t = _table(out)
    assert t['scenario'] == [0, 1, 2, 3]
    assert t['surface'] == ['dry_asphalt', 'wet_asphalt'] * 2      # sample i on every surface
    assert t['speed_kmh'] == [30.0] * 4
    assert set(DRAWN_COLUMNS) <= set(t)
    for i in range(4):
        args = shlex.split(t['command'][i])
        assert args[:2] == ['ewb-sim', 'vehicle']
        args[args.index('--out') + 1] = str(tmp_path / f'stop_{i}')
        assert ewb_sim_main(args[1:]) == 0
        metrics = json.loads((tmp_path / f'stop_{i}' / 'metrics.json').read_text())
        spec = metrics['spec']
        assert spec['surface'] == t['surface'][i] and spec['abs'] == 'rule'
        for c in ('fl', 'fr', 'rl', 'rr'):
            assert spec['pad_mu'][c] == t[f'pad_mu_{c}'][i]
            assert spec['screw_efficiency'][c] == t[f'screw_efficiency_{c}'][i]
        flat = flat_metrics(metrics)
        assert flat['max_clamp_force_N'] == max(metrics['max_clamp_force_N'].values())
        for key, value in flat.items():
            assert t[key][i] == value, key          # exactly: the same stop
        # The acceptance applied to the row's own figures.
        assert t['pass_mfdd_to_peak'][i] == (flat['mfdd_to_peak'] >= 0.92)
        assert t['pass_distance_to_ideal'][i] == (flat['distance_to_ideal'] <= 1.15)
        assert t['pass_longest_lock_s'][i] == (flat['longest_lock_s'] <= 0.1)
        assert t['pass_max_clamp_force_N'][i] == (flat['max_clamp_force_N'] <= 60000)
        assert t['pass'][i] == all(t[f'pass_{c.metric}'][i] for c in ACCEPTANCE)
    assert 'ewb-sim sweep --vehicle: 4 stops' in printed


def test_the_draws_are_per_corner_within_the_spreads_and_seeded(campaign):
    out, _ = campaign
    t = _table(out)
    args = build_parser().parse_args(['sweep', *CAMPAIGN, '--out', 'x'])
    sweep = vehicle_sweep_from_args(args)
    mu, eta = sweep.draws()
    assert mu.shape == eta.shape == (2, 4)
    for i in range(4):
        assert [t[f'pad_mu_{c}'][i] for c in ('fl', 'fr', 'rl', 'rr')] == list(mu[i // 2])
        assert [t[f'screw_efficiency_{c}'][i] for c in ('fl', 'fr', 'rl', 'rr')] == \
            list(eta[i // 2])
    assert 0.3 <= mu.min() and mu.max() <= 0.42 and 0.6 <= eta.min() and eta.max() <= 0.7
    assert len(set(mu.ravel())) == 8            # each corner its own pad
    again = vehicle_sweep_from_args(build_parser().parse_args(['sweep', *CAMPAIGN,
                                                               '--out', 'y']))
    assert again.options() == sweep.options() and again.digest() == sweep.digest()
    other = vehicle_sweep_from_args(build_parser().parse_args(
        ['sweep', *CAMPAIGN, '--seed', '8', '--out', 'y']))
    assert not np.array_equal(other.draws()[0], mu) and other.digest() != sweep.digest()


def test_the_summary_gives_each_cells_distribution_and_pass_rates(campaign):
    out, _ = campaign
    t = _table(out)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['scenarios'] == 4 and summary['computed_scenarios'] == 4
    assert len(summary['workers_used']) == 2
    assert [(c['surface'], c['speed_kmh'], c['stops']) for c in summary['cells']] == \
        [('dry_asphalt', 30.0, 2), ('wet_asphalt', 30.0, 2)]
    for cell in summary['cells']:
        rows = [i for i in range(4) if t['surface'][i] == cell['surface']]
        for metric in DISTRIBUTION_METRICS:
            values = np.array([t[metric][i] for i in rows])
            d = cell['distribution'][metric]
            assert d['median'] == pytest.approx(np.median(values), rel=1e-12)
            assert d['p5'] == pytest.approx(np.percentile(values, 5), rel=1e-12)
            assert d['p95'] == pytest.approx(np.percentile(values, 95), rel=1e-12)
            worst = values.min() if metric == 'mfdd_to_peak' else values.max()
            assert d['worst'] == worst and d['null'] == 0
        assert cell['pass_rate'] == np.mean([t['pass'][i] for i in rows])
    worst = summary['worst']['mfdd_to_peak'][0]
    assert worst['row']['mfdd_to_peak'] == min(t['mfdd_to_peak'])
    assert worst['command'] == t['command'][t['mfdd_to_peak'].index(min(t['mfdd_to_peak']))]
    assert summary['pass_rate'] == np.mean(t['pass'])


def test_a_resumed_campaign_recomputes_nothing_already_done(campaign, bin_dir, tmp_path,
                                                            capsys):
    out, _ = campaign
    target = tmp_path / 'resume'
    shutil.copytree(out / 'chunks', target / 'chunks')
    chunks = _chunks(target)
    assert len(chunks) == 2
    chunks[1].unlink()
    kept = {chunks[0]: (chunks[0].stat().st_ino, chunks[0].stat().st_mtime_ns)}
    # Through the console script: a second embedded cluster in this process would restart
    # multiprocessing's resource tracker.
    r = subprocess.run([str(bin_dir / 'ewb-sim'), 'sweep', *CAMPAIGN, '--out', str(target),
                        '--workers', '1'], capture_output=True, text=True, timeout=300,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    summary = json.loads((target / 'summary.json').read_text())
    assert summary['computed_scenarios'] == 2 and summary['resumed_scenarios'] == 2
    assert {c: (c.stat().st_ino, c.stat().st_mtime_ns) for c in kept} == kept
    # The recomputed stops are the first run's, bit for bit (same seed, same table).
    a, b = _table(out), _table(target)
    for key in a:
        if key != 'command':       # the rerun directory names the campaign's --out
            assert a[key] == b[key], key
    assert b['command'][3] == a['command'][3].replace(str(out), str(target))
    capsys.readouterr()
    assert ewb_sim_main(['sweep', *CAMPAIGN, '--out', str(target)]) == 0
    assert json.loads((target / 'summary.json').read_text())['computed_scenarios'] == 0
    assert 'Dask workers' not in capsys.readouterr().out


def test_off_asphalt_the_distance_and_mfdd_criteria_are_not_judged():
    table = pa.table({'surface': ['snow', 'dry_asphalt', 'snow', 'ice', 'wet_asphalt'],
                      'stopped': [True, True, True, False, True],
                      'mfdd_to_peak': [0.50, 0.95, 0.70, None, 0.91],
                      'distance_to_ideal': [1.60, 1.10, 1.30, None, 1.10],
                      'longest_lock_s': [0.02, 0.03, 0.15, 0.0, 0.0],
                      'max_clamp_force_N': [30e3, 59e3, 30e3, 30e3, 61e3]})
    t = _with_acceptance(table).to_pydict()
    assert t['pass_mfdd_to_peak'] == [None, True, None, None, False]
    assert t['pass_distance_to_ideal'] == [None, True, None, None, True]
    assert t['pass_longest_lock_s'] == [True, True, False, True, True]
    assert t['pass_max_clamp_force_N'] == [True, True, True, True, False]
    assert t['pass'] == [True, True, False, False, False]      # a car that never stopped fails


BAD = [
    (['--surfaces', 'dry_asphalt,mud'],
     "--surfaces='dry_asphalt,mud': burckhardt has coefficients for"),
    (['--surfaces', 'dry_asphalt,,snow'], "--surfaces='dry_asphalt,,snow': expected a"),
    (['--speeds-kmh', '30,fast'], "--speeds-kmh='30,fast': 'fast' is not a number"),
    (['--speeds-kmh', '-5'], "--speeds-kmh='-5': must lie in (0, 300]"),
    (['--speeds-kmh', '30,30.0'], "--speeds-kmh='30,30.0': a speed is given twice"),
    (['--mu-spread', '0.5:0.3'], "--mu-spread='0.5:0.3': empty range"),
    (['--mu-spread', '0.3'], "--mu-spread='0.3': expected LO:HI"),
    (['--mu-spread', '0.3:0.7'], "--mu-spread='0.3:0.7': must lie in (0, 0.6]"),
    (['--eta-spread', '0.55:0.65'], "--eta-spread='0.55:0.65': must lie in [0.585, 1]"),
    (['--eta-spread', '0.6:nan'], "--eta-spread='0.6:nan': the bounds must be finite"),
    (['--samples', '0'], "--samples='0': must be a whole number >= 1"),
    (['--seed', 'x'], "--seed='x': must be a whole number >= 0"),
    (['--abs', 'esp'], "--abs='esp': expected one of off, rule, slip"),
    (['--actuator', 'hydraulic'], "--actuator='hydraulic': expected one of ewb, ideal"),
    (['--spec', 'some.yaml'], "--spec='some.yaml': give --spec (a corner sweep) or --vehicle"),
]


@pytest.mark.parametrize('change, message', BAD, ids=[m.split('=')[0] + str(i)
                                                       for i, (_, m) in enumerate(BAD)])
def test_bad_options_are_one_line_naming_the_option_exit_2(tmp_path, capsys, change, message):
    out = tmp_path / 'never'
    with pytest.raises(SystemExit) as stop:
        ewb_sim_main(['sweep', *CAMPAIGN, *change, '--out', str(out)])
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not out.exists()


def test_a_vehicle_option_without_vehicle_is_refused(tmp_path, capsys):
    spec = tmp_path / 'spec.yaml'
    spec.write_text('scenarios: 1\n')
    for extra, message in ((['--samples', '5'], "--samples='5': is an option of a vehicle "
                            'campaign: pass --vehicle'),
                           (['--abs', 'slip'], "--abs='slip': is an option of a vehicle")):
        with pytest.raises(SystemExit) as stop:
            ewb_sim_main(['sweep', '--spec', str(spec), *extra, '--out', str(tmp_path / 'o')])
        assert stop.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    with pytest.raises(SystemExit) as stop:
        ewb_sim_main(['sweep', '--out', str(tmp_path / 'o')])
    assert stop.value.code == 2
    assert '--spec: missing' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()
