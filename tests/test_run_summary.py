"""What ``ewb-sim run`` tells an engineer: the summary and the plot (no ROS).

The two cases a newcomer met: holding 30 kN at mu_p 0.6 draws -34.7 A, several times what the
motor can carry continuously; and with ``motor_current_limit_A=10`` the run diverges to
89 kN at -94.6 A because 10 A cannot hold the self-locking wedge. The expected figures are
derived here from the trace and the model, not copied from a run.
"""

from __future__ import annotations

import json
import math
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ewb_plant.params import nominal_params
from ewb_sim.bound import bound_for_spec
from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import STEADY_WINDOW, TRACE_COLUMNS, compute_metrics
from ewb_sim.plots import TITLE_WIDTH, run_figure
from ewb_sim.spec import RunSpec, validate
from ewb_sim.summary import (WIDTH, WINDING_TEMPERATURE_RISE_K,
                             WINDING_THERMAL_RESISTANCE_K_PER_W, format_summary,
                             holding_current_A, scenario_line)
from ewb_sim.trace import run_keeping_estimates
from ros_support import BIN

pytestmark = pytest.mark.timeout(180)
HOLD_0_2 = holding_current_A(nominal_params(), 0.2, 30000.0, 0.65)


def ewb_sim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / 'ewb-sim'), *args], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)


def _column(out: Path, name: str) -> np.ndarray:
    return read_trace_csv(out / 'trace.csv')[:, TRACE_COLUMNS.index(name)]


def _joined(text: str) -> str:
    """The summary with its wrapped lines joined (a fact may straddle a line break)."""
    return ' '.join(text.split())


def _summary(**spec: object) -> str:
    s = validate(RunSpec(**spec))            # type: ignore[arg-type]
    trace = run_keeping_estimates(s)
    return format_summary(compute_metrics(trace, bound_for_spec(s)), s, trace)


def test_the_holding_current_at_mu_0_6_is_flagged_against_the_continuous_current(tmp_path):
    out = tmp_path / 'hold'
    r = ewb_sim('run', '--mu', '0.6', '--out', str(out), '--no-plot')
    assert r.returncode == 0, r.stderr
    text = _joined(r.stdout)
    assert r.stdout.startswith('scenario: adaptive SMC')
    assert 'mu_p 0.6' in text.split(' tracking ')[0] and 'None' not in r.stdout
    current = _column(out, 'current_A')
    held = float(np.mean(current[-int(round(STEADY_WINDOW * len(current))):]))
    params = nominal_params()
    # The model's equilibrium is what the run holds (to 0.1 A), and it is negative: self-locking.
    assert held < 0 and held == pytest.approx(holding_current_A(params, 0.6, 30000.0, 0.65),
                                              abs=0.1)
    continuous = math.sqrt(WINDING_TEMPERATURE_RISE_K / WINDING_THERMAL_RESISTANCE_K_PER_W
                           / params.motor_resistance_ohm)
    assert f'holding current {held:+.1f} A' in text
    assert (f'holding 30.0 kN draws {held:+.1f} A, {abs(held) / continuous:.1f}x the '
            f'{continuous:.1f} A the motor can carry continuously') in text
    assert f'{held ** 2 * params.motor_resistance_ohm:.0f} W in the winding' in text
    assert 'the wedge self-locks' in text and 'verdict: pass (3 of 3 criteria met)' in text
    settling = json.loads((out / 'metrics.json').read_text())['settling_time_s']
    assert f'settling time (+-2 % band) {settling:.3f} s pass (<= 0.25 s)' in text


def test_a_current_limit_that_cannot_hold_the_wedge_is_named_as_the_cause(tmp_path):
    out = tmp_path / 'limit'
    r = ewb_sim('run', '--mu', '0.6', '--set', 'motor_current_limit_A=10', '--out', str(out),
                '--no-plot')
    assert r.returncode == 0, r.stderr
    text = _joined(r.stdout)
    force, current = _column(out, 'clamp_force_N'), _column(out, 'current_A')
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['diverged'] is True and 'None' not in r.stdout
    peak = current[np.argmax(np.abs(current))]
    assert peak < -10.0                     # far past the limit, driven by the wedge
    assert (f'DIVERGED: the clamp force ran away to {force.max() / 1e3:.1f} kN') in text
    assert f'with {peak:+.1f} A in the motor' in text
    need = holding_current_A(nominal_params(), 0.6, 30000.0, 0.65)
    assert (f'motor_current_limit_A = 10 A cannot hold the wedge: holding 30.0 kN at mu_p 0.6 '
            f'needs {need:+.1f} A') in text
    assert f'10 A holds at most {30.0 * 10 / abs(need):.1f} kN' in text
    assert f'Raise the limit above {abs(need):.1f} A' in text
    assert 'settling time (+-2 % band) n/a (diverged at t = ' in text
    assert 'verdict: FAIL (0 of 3 criteria met)' in text
    # A metric that does not apply says why instead of None.
    assert 'mu RMS error (t >= 0.5 s) n/a (diverged at ' in text


@pytest.mark.parametrize('spec, expected', [
    ({'demand': 'sine:15000,3000,5', 'reference': 'step', 'duration_s': 1.0},
     ['settling time (+-2 % band) n/a (no step demand: the demand repeats at 5 Hz)',
      'periodic tracking 5 Hz: amplitude ratio',
      'time-optimal settling n/a (computed for a step at t = 0 with a constant mu_p only)']),
    ({'mu_profile': '0.35', 'duration_s': 0.3},
     ['mu RMS error (t >= 0.5 s) n/a (the run ends at 0.299 s, before t = 0.5 s)',
      'periodic tracking n/a (the demand does not repeat)']),
    ({'controller': 'pi', 'mu_profile': '0.35', 'duration_s': 0.3},
     ['mu estimate n/a (pi does not estimate mu: mu-hat is its design value 0.35)',
      'criteria met)']),
    ({'mu_profile': '0.2', 'duration_s': 0.5,
      'param_overrides': (('motor_current_limit_A', 10.0),)},
     ['settling time (+-2 % band) n/a (never settled: still outside the band at the end)',
      'holding current n/a (never settled)',
      # The model's holding current at mu_p 0.2 (positive: the wedge does not self-lock).
      'cannot hold the wedge: holding 30.0 kN at mu_p 0.2 needs '
      f'{HOLD_0_2:+.1f} A, and 10 A holds at most {30.0 * 10 / HOLD_0_2:.1f} kN']),
    ({'demand': 'step:20000,0.3', 'duration_s': 0.6},
     ['after the demand moved at 0.299 s) pass (<= 0.25 s)']),
])
def test_every_metric_that_does_not_apply_says_why(spec, expected):
    text = _summary(**spec)
    assert 'None' not in text
    assert all(len(line) <= WIDTH for line in text.splitlines()), text
    for fact in expected:
        assert fact in _joined(text), (fact, text)


def test_open_loop_says_there_is_no_demand_and_no_law(tmp_path):
    profile = tmp_path / 'u.csv'
    profile.write_text('t,voltage_V\n0.0,2.0\n')
    text = _joined(_summary(voltage_profile=str(profile), duration_s=0.2))
    assert 'open loop, voltage' in text and 'None' not in text
    assert 'settling time (+-2 % band) n/a (open loop: no demand)' in text
    assert 'mu estimate n/a (open loop: no law)' in text
    assert 'verdict: n/a (no criterion applies)' in text


def test_the_plot_names_the_scenario_and_shows_estimate_current_band_and_settling():
    spec = validate(RunSpec(mu_profile='0.6', duration_s=0.4))
    trace = run_keeping_estimates(spec)
    metrics = compute_metrics(trace)
    fig = run_figure(trace, scenario_line(spec), metrics)
    force_ax, _, current_ax, _ = fig.axes[:4]
    assert force_ax.get_title() == '\n'.join(textwrap.wrap(scenario_line(spec), TITLE_WIDTH))
    assert 'mu_p 0.6' in force_ax.get_title()
    lines = {ln.get_label(): ln for ln in force_ax.get_lines()}
    estimate = lines["$\\hat F_N$ (the law's estimate)"]
    assert trace.clamp_force_hat_N is not None
    np.testing.assert_array_equal(estimate.get_ydata(), trace.clamp_force_hat_N / 1e3)
    # The estimate is the law's, not the plant's force: they differ while mu-hat is off.
    assert np.max(np.abs(trace.clamp_force_hat_N - trace.clamp_force_N)) > 1.0
    marker = lines[f'settled at {metrics["settling_time_s"]:.3f} s']
    assert list(marker.get_xdata()) == [metrics['settling_time_s']] * 2
    band = next(p for p in force_ax.patches if p.get_label() == '$\\pm$2 % band')
    ys = band.get_path().transformed(band.get_patch_transform()).vertices[:, 1]
    assert (ys.min(), ys.max()) == pytest.approx((30.0 * 0.98, 30.0 * 1.02))
    assert current_ax.get_ylabel() == 'motor current [A]'
    np.testing.assert_array_equal(current_ax.get_lines()[0].get_ydata(), trace.current_A)


def test_the_trace_csv_carries_f_n_hat_as_its_last_column(tmp_path):
    out = tmp_path / 'run'
    r = ewb_sim('run', '--mu', '0.35', '--duration', '0.2', '--out', str(out), '--no-plot')
    assert r.returncode == 0, r.stderr
    trace = run_keeping_estimates(validate(RunSpec(mu_profile='0.35', duration_s=0.2)))
    data = read_trace_csv(out / 'trace.csv', (*TRACE_COLUMNS, 'clamp_force_hat_N'))
    assert data.shape == (200, len(TRACE_COLUMNS) + 1)
    np.testing.assert_array_equal(data[:, -1], trace.clamp_force_hat_N)
    # A reader that asks for the nine columns still gets them.
    assert read_trace_csv(out / 'trace.csv').shape == (200, len(TRACE_COLUMNS))


def test_without_trace_or_scenario_the_summary_still_says_why_not_none():
    """What another tool has at hand: the metrics and a line naming the run (a bag, say)."""
    s = validate(RunSpec(mu_profile='0.6', duration_s=0.3,
                         param_overrides=(('motor_current_limit_A', 10.0),)))
    metrics = compute_metrics(run_keeping_estimates(s))
    for text in (format_summary(metrics, s), format_summary(metrics, 'bag severe_x, corner fl')):
        joined = _joined(text)
        assert 'None' not in text and 'peak current n/a (no trace given)' in joined
        assert 'settling time (+-2 % band) n/a (diverged)' in joined
    assert _joined(format_summary(metrics, 'bag severe_x')).startswith('scenario: bag severe_x')
