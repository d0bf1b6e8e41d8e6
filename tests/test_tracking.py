"""Demand tracking: profiles everywhere, the time-optimal law against the 12 V bound,
sine and ABS-like demands, the frequency response. Offline; the ROS side is
test_tracking_ros.py."""

from __future__ import annotations

import itertools
import json
import math
import subprocess

import numpy as np
import pytest

from ewb_controller.asmc import ReducedSMC, SMCConfig, braking_curve
from ewb_controller.demand_profiles import ABS_DEFAULT_START_S, parse_demand_profile
from ewb_plant.simulator import EWBSimulator
from ewb_sim.bode import bandwidth_hz, frequency_response
from ewb_sim.bound import settling_bound, sine_tracking_limit
from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import METRIC_KEYS, TRACE_COLUMNS, compute_metrics, tracking_figures
from ewb_sim.runner import Scenario, simulate
from ewb_sim.spec import RunSpec, run_spec, validate

TIME_OPTIMAL = SMCConfig(reference='step', sliding_law='time-optimal')
FORCES = (5000.0, 10000.0, 20000.0, 30000.0)
MUS = (0.2, 0.35, 0.6)
ETAS = (0.585, 0.65, 0.715)


def ewb_sim(bin_dir, *args, timeout=180):
    return subprocess.run([str(bin_dir / 'ewb-sim'), *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


# -- profiles ------------------------------------------------------------------------------------
def test_abs_pattern_is_release_hold_apply_hold_at_its_frequency():
    f = parse_demand_profile('abs:20000,0.6,5,0.3')
    low = 8000.0
    assert f(0.0) == 20000.0 and f(0.2999) == 20000.0            # initial application
    period = 0.2
    c0 = 0.3
    assert f(c0 + 0.05 * period) == pytest.approx(0.5 * (20000.0 + low))   # mid release
    assert f(c0 + 0.1 * period) == pytest.approx(low)
    assert f(c0 + 0.3 * period) == pytest.approx(low)                      # hold low
    assert f(c0 + 0.6 * period) == pytest.approx(0.5 * (20000.0 + low))   # mid apply
    assert f(c0 + 0.85 * period) == 20000.0                                # hold peak
    t = np.arange(0.3, 2.0, 1e-4)
    values = np.array([f(x) for x in t])
    assert values.min() == pytest.approx(low) and values.max() == 20000.0
    # Periodic, and continuous once the modulation has begun (ramps, no jumps).
    assert np.max(np.abs(values[2000:] - values[:-2000])) < 1e-6
    assert np.max(np.abs(np.diff(values))) < 20000.0 * 0.6 / (0.1 * period) * 1e-4 * 1.001
    assert parse_demand_profile('abs:20000,1,5')(ABS_DEFAULT_START_S + 0.05) == 0.0


@pytest.mark.parametrize('spec, named', [
    ('abs:20000,1.5,5', 'DEPTH=1.5'), ('abs:0,0.5,5', 'PEAK=0'), ('abs:20000,0.5,0', 'HZ=0'),
    ('abs:20000,0.5,5,-1', 'START_S=-1'), ('abs:20000,0.5', 'expected step'),
    ('abs:nan,0.5,5', 'finite')])
def test_bad_abs_specs_are_refused_naming_the_field(spec, named):
    with pytest.raises(ValueError) as err:
        parse_demand_profile(spec)
    assert named in str(err.value) and spec in str(err.value)


def test_ewb_sim_run_plays_the_demand_and_force_is_its_shorthand(bin_dir, tmp_path):
    spec = 'abs:15000,0.6,8'
    r = ewb_sim(bin_dir, 'run', '--demand', spec, '--reference', 'step', '--duration', '0.6',
                '--out', str(tmp_path / 'abs'), '--no-plot')
    assert r.returncode == 0, r.stderr
    data = read_trace_csv(tmp_path / 'abs' / 'trace.csv')
    f = parse_demand_profile(spec)
    t = data[:, TRACE_COLUMNS.index('t')]
    assert np.array_equal(data[:, TRACE_COLUMNS.index('demand_N')], [f(x) for x in t])
    m = json.loads((tmp_path / 'abs' / 'metrics.json').read_text())
    assert tuple(m) == METRIC_KEYS
    assert m['demand_frequency_hz'] == pytest.approx(8.0, rel=1e-3)
    # --force F is --demand step:F: the same run, bit for bit.
    for name, args in (('force', ['--force', '5000']), ('demand', ['--demand', 'step:5000'])):
        r = ewb_sim(bin_dir, 'run', *args, '--duration', '0.2', '--out', str(tmp_path / name),
                    '--no-plot')
        assert r.returncode == 0, r.stderr
    assert np.array_equal(read_trace_csv(tmp_path / 'force' / 'trace.csv'),
                          read_trace_csv(tmp_path / 'demand' / 'trace.csv'))


@pytest.mark.parametrize('args, named', [
    (['--demand', 'sine:50000,20000,5'], 'above max_clamp_force_N'),
    (['--demand', 'abs:20000,2,5'], 'DEPTH=2'),
    (['--demand', 'csv:/nonexistent.csv'], '/nonexistent.csv'),
    (['--demand', 'step:5000', '--force', '5000'], 'not allowed with'),
    (['--sliding-law', 'fast'], "'fast'")])
def test_bad_demand_options_exit_2_and_write_nothing(bin_dir, tmp_path, args, named):
    out = tmp_path / 'never'
    r = ewb_sim(bin_dir, 'run', *args, '--out', str(out))
    assert r.returncode == 2 and named in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr and not out.exists()


# -- tracking figures ----------------------------------------------------------------------------
@pytest.mark.parametrize('hz, ratio, lag_deg', [(5.0, 0.95, 10.0), (7.3, 0.5, 100.0),
                                                (4.1, 1.2, -170.0), (33.0, 0.7, 179.0)])
def test_tracking_figures_recover_a_known_response(hz, ratio, lag_deg):
    t = np.arange(1000) * 1e-3
    demand = 15000.0 + 3000.0 * np.sin(2 * math.pi * hz * t)
    force = 15000.0 + ratio * 3000.0 * np.sin(2 * math.pi * hz * t - math.radians(lag_deg))
    fig = tracking_figures(t, demand, force)
    assert fig['demand_frequency_hz'] == pytest.approx(hz, rel=1e-4)
    assert fig['amplitude_ratio'] == pytest.approx(ratio, rel=1e-4)
    assert fig['phase_lag_deg'] == pytest.approx(lag_deg, abs=0.05)
    err = force[500:] - demand[500:]
    assert fig['tracking_rms_error_N'] == pytest.approx(np.sqrt(np.mean(err ** 2)))


def test_tracking_figures_of_a_step_or_a_non_periodic_demand_have_no_frequency():
    t = np.arange(1000) * 1e-3
    step = tracking_figures(t, np.full(1000, 5000.0), np.full(1000, 5010.0))
    assert step['tracking_rms_error_N'] == pytest.approx(10.0)
    assert step['demand_frequency_hz'] is None and step['amplitude_ratio'] is None
    ramp = 1000.0 + 1e4 * t
    assert tracking_figures(t, ramp, ramp)['demand_frequency_hz'] is None
    slow = 15000.0 + 3000.0 * np.sin(2 * math.pi * 3.0 * t)      # 1.5 periods in the half
    assert tracking_figures(t, slow, slow)['demand_frequency_hz'] is None


# -- the time-optimal law against the 12 V bound -------------------------------------------------
@pytest.fixture(scope='module')
def step_grid(params):
    """Every step of the goal: the time-optimal law (its command reaching the plant unclipped,
    so |u| <= 12 V is the law's own) and the bound for the same plant."""
    plant_params = params.replace(supply_voltage_max_V=1e6)
    rows = {}
    for force, mu, eta in itertools.product(FORCES, MUS, ETAS):
        trace = simulate(EWBSimulator(plant_params, mu, eta),
                         ReducedSMC(params, TIME_OPTIMAL, 1e-3),
                         parse_demand_profile(f'step:{force}'), Scenario(0.3, 1000.0))
        m = compute_metrics(trace)
        bound = settling_bound(params, mu, force, screw_efficiency=eta).settling_time_s
        rows[force, mu, eta] = (m, bound, float(np.max(np.abs(trace.voltage_V))))
    return rows


def test_step_settling_within_1_1x_of_the_12v_bound(step_grid, report):
    worst = {}
    for (force, mu, eta), (m, bound, u_peak) in step_grid.items():
        case = f'{force:g} N mu_p={mu} eta_p={eta}'
        assert m['settling_time_s'] is not None, case
        ratio = m['settling_time_s'] / bound
        worst[force] = max(worst.get(force, 0.0), ratio)
        assert ratio <= 1.1, (case, m['settling_time_s'], bound)
        assert m['overshoot_pct'] <= 1.0, case
        assert u_peak <= 12.0 + 1e-9, case
    report('time-optimal law, worst settling / 12 V bound over mu_p, eta_p: ' + ', '.join(
        f'{f / 1e3:g} kN {r:.3f}' for f, r in worst.items()) + '; worst overshoot '
        f'{max(m["overshoot_pct"] for m, _, _ in step_grid.values()):.2f} %')


def test_the_paper_law_is_the_default_and_is_slow_at_small_demands(params, report):
    """The default stays the paper's (Tables 1-2 unchanged); at 5 kN it takes ~2x the bound,
    which is what was measured before and the time-optimal law removes."""
    assert SMCConfig().sliding_law == 'paper'
    m = compute_metrics(run_spec(RunSpec(reference='step', force_N=5000.0,
                                         mu_profile='0.35', duration_s=0.3)))
    bound = settling_bound(params, 0.35, 5000.0).settling_time_s
    report(f'paper law at 5 kN, mu_p 0.35: settling {m["settling_time_s"]:.3f} s = '
           f'{m["settling_time_s"] / bound:.2f}x the bound {bound:.3f} s')
    assert m['settling_time_s'] / bound > 1.5


@pytest.mark.parametrize('mu', MUS)
def test_both_laws_reach_the_same_steady_mu_estimate(mu):
    """The prediction-error adaptation has eq 50's fixed point: Table 1's steady-state errors
    come out the same under either law."""
    err = {law: compute_metrics(run_spec(RunSpec(reference='step', mu_profile=repr(mu),
                                                 sliding_law=law)))['mu_error_final']
           for law in ('paper', 'time-optimal')}
    assert err['time-optimal'] == pytest.approx(err['paper'], abs=1e-6)


def test_braking_curve_stops_exactly_where_it_says(params):
    """The surface's curve: from the speed it gives, braking at decel + drag * w covers exactly
    the distance asked (integrated in closed form here)."""
    drag, decel = 100.5, 57000.0
    for e in (1e-6, 0.01, 0.3, 5.0, 60.0):
        w, slope = braking_curve(e, decel, drag)
        stop_time = math.log1p(drag * w / decel) / drag
        distance = (w + decel / drag) * (1 - math.exp(-drag * stop_time)) / drag \
            - decel * stop_time / drag
        assert distance == pytest.approx(e, rel=1e-9)
        w2, _ = braking_curve(e * (1 + 1e-6), decel, drag)
        assert slope == pytest.approx((w2 - w) / (e * 1e-6), rel=1e-4)


# -- sine and ABS-like demands -------------------------------------------------------------------
@pytest.fixture(scope='module')
def sine_runs():
    runs = {}
    for law, mu in itertools.product(('paper', 'time-optimal'), MUS):
        spec = validate(RunSpec(reference='step', demand='sine:15000,3000,5',
                                mu_profile=repr(mu), sliding_law=law))
        runs[law, mu] = compute_metrics(run_spec(spec))
    return runs


def test_5hz_sine_is_tracked_within_10_percent(sine_runs, report):
    for (law, mu), m in sine_runs.items():
        assert m['demand_frequency_hz'] == pytest.approx(5.0, rel=1e-3)
        assert 0.9 <= m['amplitude_ratio'] <= 1.1, (law, mu, m['amplitude_ratio'])
        assert 0.0 < m['phase_lag_deg'] < 45.0, (law, mu)
    for law in ('paper', 'time-optimal'):
        report(f'5 Hz +-3 kN sine at 15 kN, {law}: amplitude ratio ' + ', '.join(
            f'{sine_runs[law, mu]["amplitude_ratio"]:.3f}' for mu in MUS) + ', phase lag '
            + ', '.join(f'{sine_runs[law, mu]["phase_lag_deg"]:.1f}' for mu in MUS)
            + ' deg (mu_p 0.2, 0.35, 0.6)')
    # The time-optimal surface's steeper terminal slope lags less than the paper's 80 1/s.
    for mu in MUS:
        assert sine_runs['time-optimal', mu]['phase_lag_deg'] < \
            sine_runs['paper', mu]['phase_lag_deg']


@pytest.mark.parametrize('spec', ('abs:15000,0.6,8', 'abs:30000,0.8,10', 'abs:10000,0.7,4'))
@pytest.mark.parametrize('mu', MUS)
def test_mu_estimate_stays_within_0_02_during_the_abs_pattern(spec, mu, report):
    """Time-optimal law: the prediction-error adaptation reads q from the motor's response
    whatever the demand does. (The paper's eq 50 does not: with the step reference it takes the
    demand's motion, which it is not told about, for model error - reported, not asserted.)"""
    runs = {}
    for law in ('time-optimal', 'paper'):
        trace = run_spec(validate(RunSpec(reference='step', demand=spec, mu_profile=repr(mu),
                                          sliding_law=law, duration_s=1.5)))
        during = trace.t >= ABS_DEFAULT_START_S
        runs[law] = float(np.max(np.abs(trace.mu_hat - trace.mu_true)[during]))
        assert np.all(np.isfinite(trace.voltage_V)) and np.max(np.abs(trace.voltage_V)) <= 12
    report(f'{spec}, mu_p {mu}: max |mu_hat - mu_p| during the pattern: time-optimal '
           f'{runs["time-optimal"]:.4f}, paper {runs["paper"]:.4f}')
    assert runs['time-optimal'] <= 0.02


# -- frequency response --------------------------------------------------------------------------
def test_bandwidth_sits_at_the_supply_limit(params, report):
    """Below the supply-limited frequency of the +-3 kN sine the loop tracks it; well above it
    no law can, and the -3 dB bandwidth lies beyond the limit (saturated tracking still carries
    a fundamental)."""
    mu = 0.35
    limit = sine_tracking_limit(params, mu, 15000.0, 3000.0)
    base = RunSpec(reference='step', mu_profile=repr(mu), sliding_law='time-optimal')
    freqs = [0.5 * limit, 0.8 * limit, 1.5 * limit, 3.0 * limit, 6.0 * limit]
    rows = frequency_response(base, 15000.0, 3000.0, freqs)
    ratio = [r['amplitude_ratio'] for r in rows]
    assert 0.95 <= ratio[0] <= 1.05 and 0.9 <= ratio[1] <= 1.1
    assert ratio[3] < 0.9 and ratio[4] < ratio[3]
    bw = bandwidth_hz(rows)
    assert bw is not None and limit < bw
    report(f'mu_p {mu}, +-3 kN at 15 kN: supply-limited sine {limit:.2f} Hz, time-optimal '
           f'law -3 dB at {bw:.1f} Hz; amplitude ratio at 0.5/0.8/1.5/3/6x the limit: '
           + ', '.join(f'{a:.3f}' for a in ratio))


def test_ewb_sim_bode_writes_png_and_json(bin_dir, tmp_path):
    out = tmp_path / 'bode'
    r = ewb_sim(bin_dir, 'bode', '--freqs', '2,5,30', '--mu', '0.35',
                '--sliding-law', 'time-optimal', '--out', str(out))
    assert r.returncode == 0, r.stderr
    assert (out / 'bode.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    data = json.loads((out / 'bode.json').read_text())
    (curve,) = data['curves']
    assert [row['frequency_hz'] for row in curve['rows']] == [2.0, 5.0, 30.0]
    five = validate(RunSpec(reference='step', mu_profile='0.35', sliding_law='time-optimal',
                            demand='sine:15000.0,3000.0,5.0', duration_s=1.4))
    m = compute_metrics(run_spec(five))
    assert curve['rows'][1]['amplitude_ratio'] == pytest.approx(m['amplitude_ratio'], rel=1e-12)
    r = ewb_sim(bin_dir, 'bode', '--mean', '1000', '--out', str(tmp_path / 'never'))
    assert r.returncode == 2 and '--mean' in r.stderr and not (tmp_path / 'never').exists()


def test_the_trace_takes_demands_logged_out_of_stamp_order():
    """A recorder logs by reception time; a reliable reader's repair of a lost demand is
    received after the demands behind it. Each row still gets the demand stamped at or
    before its sample, as the controller (which waits for it) answered."""
    from ewb_msgs_py import cdr
    from ewb_sim.trace import TraceAssembler
    enc, dem = cdr.EncoderWriter('/ewb_plant'), cdr.WrenchWriter('/ewb_demand')
    force = cdr.WrenchWriter('ewb_pad')
    period = 1_000_000
    msgs = []
    for k in range(100):
        msgs.append(('/ewb/encoder', enc(k * period, 0.001 * k, 0.0)))
        msgs.append(('/ewb/clamp_force', force(k * period, 10.0 * k)))
        if not 40 <= k < 65:                                   # lost, repaired below
            msgs.append(('/ewb/clamp_force_demand', dem(k * period, 100.0 * k)))
        if k == 80:
            msgs += [('/ewb/clamp_force_demand', dem(j * period, 100.0 * j))
                     for j in range(40, 65)]
    msgs.append(('/ewb/clamp_force_demand', dem(50 * period, -1.0)))   # a repeat: ignored
    asm = TraceAssembler()
    for topic, data in msgs:
        asm.add(topic, data)
    trace = asm.traces()['']
    assert len(trace.t) == 99
    assert np.array_equal(trace.demand_N, 100.0 * np.arange(99))
