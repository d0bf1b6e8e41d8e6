"""The physical bounds of ewb_sim.bound against brute force and the simulator."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from ewb_plant.discretize import zoh_discretize
from ewb_plant.model import full_model
from ewb_plant.simulator import EWBSimulator
from ewb_sim.bound import (MAX_OVERSHOOT, hold_voltage, max_force_after, settling_bound,
                           sine_tracking_limit)
from ewb_sim.metrics import compute_metrics
from ewb_sim.runner import Scenario, simulate_open_loop

U_MAX = 12.0
DT = 1e-3


def bang_bang_forces(params, mu, steps):
    """Clamp force at sample ``steps`` for every sign sequence of +-U_max, stepping the plant
    simulator itself (depth-first: each prefix is simulated once)."""
    plant = EWBSimulator(params, mu)
    out = {}

    def walk(state, prefix):
        if len(prefix) == steps:
            plant.reset(state)
            out[prefix] = plant.clamp_force_N
            return
        for sign in (1, -1):
            plant.reset(state)
            plant.step(sign * U_MAX, DT)
            walk(plant.state.copy(), prefix + (sign,))
    walk(np.zeros(5), ())
    return out


@pytest.mark.parametrize('mu', (0.2, 0.35, 0.6))
def test_largest_reachable_force_equals_the_best_bang_bang_sequence(params, mu):
    """A linear objective on the box |u| <= U_max has its optimum at a vertex: the LP's
    maximum is the best of the 2^n bang-bang sequences, found by brute force here."""
    steps = 10
    brute = bang_bang_forces(params, mu, steps)
    best_seq, best = max(brute.items(), key=lambda kv: kv[1])
    lp, u = max_force_after(params, mu, steps)
    assert lp == pytest.approx(best, rel=1e-9)
    assert np.array_equal(np.sign(np.round(u / U_MAX, 6)), np.array(best_seq, dtype=float))
    # Reach time: the first sample at which a force is reachable is the same both ways.
    target = 0.8 * best
    lp_steps = next(n for n in range(1, steps + 1) if max_force_after(params, mu, n)[0] >= target)
    brute_steps = next(n for n in range(1, steps + 1)
                       if max(bang_bang_forces(params, mu, n).values()) >= target)
    assert lp_steps == brute_steps


def _replay(params, mu, eta, inputs, hold, demand, extra=60):
    u = np.r_[inputs, np.full(extra, hold)]
    trace = simulate_open_loop(EWBSimulator(params, mu, eta), lambda t: u[int(round(t / DT))],
                               Scenario(len(u) * DT, 1.0 / DT))
    trace.demand_N[:] = demand
    return trace, compute_metrics(trace)


@pytest.mark.parametrize('mu, eta, force', [(0.2, 0.585, 5000.0), (0.35, 0.65, 10000.0),
                                            (0.6, 0.715, 30000.0), (0.2, 0.65, 30000.0)])
def test_the_bound_is_achieved_by_its_own_inputs_in_the_simulator(params, mu, eta, force):
    """Replayed through the plant simulator, the LP's inputs settle exactly at the bound as the
    project measures settling, within the overshoot limit and the supply."""
    b = settling_bound(params, mu, force, screw_efficiency=eta)
    _, m = _replay(params, mu, eta, b.voltage_V, b.hold_voltage_V, force)
    assert m['settling_time_s'] == pytest.approx(b.settling_time_s, abs=1e-12)
    assert m['overshoot_pct'] <= 100 * MAX_OVERSHOOT + 1e-9
    assert np.max(np.abs(b.voltage_V)) <= U_MAX + 1e-9
    assert b.hold_voltage_V == pytest.approx(hold_voltage(params, mu, force, eta), rel=1e-12)


@pytest.mark.parametrize('mu', (0.2, 0.35, 0.6))
def test_no_bang_bang_then_hold_sequence_settles_before_the_bound(params, mu):
    """Brute force on a short horizon: every sequence of +-U_max for m <= 13 periods, then the
    hold voltage. Those that settle within the overshoot limit do so no earlier than the LP
    bound (the replay test above shows the bound itself is reached)."""
    force = 3000.0
    bound = settling_bound(params, mu, force)
    model = full_model(params, mu)
    step = zoh_discretize(model.A, model.B, DT)
    tail = 40
    settled = []
    for m in range(1, 14):
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=m)))
        u = np.hstack([U_MAX * signs, np.full((len(signs), tail), bound.hold_voltage_V)])
        x = np.zeros((len(signs), 5))
        f = np.zeros((len(signs), m + tail + 1))
        for k in range(m + tail):
            x = x @ step.Ad.T + np.outer(u[:, k], step.Bd[:, 0])
            f[:, k + 1] = x @ model.C[0]
        outside = np.abs(f - force) > 0.02 * force
        ok = (f.max(axis=1) <= (1 + MAX_OVERSHOOT) * force) & ~outside[:, -1]
        last_out = f.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1)
        settled.extend(((last_out + 1) * DT)[ok])
    assert len(settled) > 0
    assert min(settled) >= bound.settling_time_s - 1e-12


def test_the_bound_grows_with_the_demand_and_refuses_what_the_supply_cannot_hold(params):
    bounds = [settling_bound(params, 0.35, f).steps for f in (2000.0, 5000.0, 10000.0, 30000.0)]
    assert bounds == sorted(bounds) and len(set(bounds)) == 4
    # mu_p 0.6 self-reinforces: 60 kN needs about -13.9 V to hold, beyond 12 V.
    with pytest.raises(ValueError, match='beyond the 12 V supply'):
        settling_bound(params, 0.6, 60000.0)
    with pytest.raises(ValueError, match='demand_N'):
        settling_bound(params, 0.35, -5.0)


@pytest.mark.parametrize('mu', (0.2, 0.35))
def test_at_the_sine_limit_the_supply_is_exactly_used(params, mu):
    """At the limit frequency the steady-state input that tracks the sine peaks at U_max:
    driven open loop with it (the plant simulator, 0.1 ms steps), the clamp force is the sine."""
    mean, amp = 15000.0, 3000.0
    hz = sine_tracking_limit(params, mu, mean, amp)
    m = full_model(params, mu)
    w = 2 * math.pi * hz
    g = complex(m.C[0] @ np.linalg.solve(1j * w * np.eye(5) - m.A, m.B[:, 0]))
    u_mean, u_amp, u_phase = mean / m.dc_gain(), amp / abs(g), -np.angle(g)
    assert abs(u_mean) + u_amp == pytest.approx(U_MAX, rel=1e-6)
    dt = 1e-4
    plant = EWBSimulator(params, mu)
    periods = 6 if mu == 0.35 else 40          # mu 0.35: the slow pole is nearly at 0
    n = int(round(periods / hz / dt))
    forces, times = [], []
    # Start on the periodic solution's state so no slow transient is left to decay.
    x0 = np.real(np.linalg.solve(1j * w * np.eye(5) - m.A, m.B[:, 0]) * u_amp
                 * np.exp(1j * (u_phase - math.pi / 2)))
    x0 += np.linalg.solve(-m.A, m.B[:, 0]) * u_mean
    plant.reset(x0)
    for k in range(n):
        t = (k + 0.5) * dt
        forces.append(plant.clamp_force_N)
        times.append(k * dt)
        plant.step(u_mean + u_amp * math.sin(w * t + u_phase), dt)
    f = np.array(forces)[-int(round(1 / hz / dt)):]
    assert np.max(f) == pytest.approx(mean + amp, rel=2e-3)
    assert np.min(f) == pytest.approx(mean - amp, rel=2e-3)
    # Above the limit the same sine needs more than the supply.
    assert sine_tracking_limit(params, mu, mean, 2 * amp) < hz


def test_ewb_sim_bound_prints_the_lp_figures(bin_dir):
    r = subprocess.run([str(bin_dir / 'ewb-sim'), 'bound', '--force', '5000,30000', '--mu',
                        '0.2,0.6', '--sine', '15000,3000', '--json'], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    from ewb_plant.params import nominal_params
    p = nominal_params()
    for row in out['steps']:
        assert row['settling_bound_s'] == pytest.approx(
            settling_bound(p, row['pad_mu'], row['demand_N']).settling_time_s)
    for row in out['sines']:
        assert row['tracking_limit_hz'] == pytest.approx(
            sine_tracking_limit(p, row['pad_mu'], 15000.0, 3000.0))


@pytest.mark.parametrize('args, named', [
    (['--force', '-5'], '--force'), (['--mu', 'x'], '--mu'), (['--eta', '2'], '--eta=2.0'),
    (['--sine', '1000,3000'], '--sine'), (['--mu', '-0.3'], 'pad_mu=-0.3'),
    (['--params', '/nonexistent.yaml'], '/nonexistent.yaml')])
def test_ewb_sim_bound_refuses_bad_options(bin_dir, args, named):
    r = subprocess.run([str(bin_dir / 'ewb-sim'), 'bound', *args], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and named in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr


BOUND_OF_A_RUN = """
import json, sys
from ewb_sim.bound import bound_for_spec, settling_bound
from ewb_sim.spec import RunSpec, validate
spec = validate(RunSpec(force_N=float(sys.argv[1]), mu_profile='0.35'))
got = bound_for_spec(spec)
fresh = None
if sys.argv[2] == 'compare':
    fresh = settling_bound(spec.plant_params(), 0.35, float(sys.argv[1]),
                           screw_efficiency=spec.eta, rate_hz=spec.rate_hz).settling_time_s
print(json.dumps({'bound': got, 'fresh': fresh, 'lp': 'scipy.optimize' in sys.modules}))
"""


def _bound_of_a_run(cache, force_N, compare=False):
    env = {**os.environ, 'EWB_CACHE_DIR': str(cache)}
    out = subprocess.run([sys.executable, '-c', BOUND_OF_A_RUN, str(force_N),
                          'compare' if compare else 'no'], capture_output=True, text=True,
                         env=env, timeout=120, check=True).stdout
    return json.loads(out)


def test_a_runs_bound_is_kept_on_disk_and_read_back_without_the_solver(tmp_path):
    first = _bound_of_a_run(tmp_path, 20000.0, compare=True)
    assert first['lp'] and first['bound'] == first['fresh'] > 0.0
    files = list((tmp_path / 'bounds').glob('*.json'))
    assert len(files) == 1
    again = _bound_of_a_run(tmp_path, 20000.0)
    assert again == {'bound': first['bound'], 'fresh': None, 'lp': False}
    # Another step is another file; a damaged file is computed again and rewritten.
    other = _bound_of_a_run(tmp_path, 10000.0)
    assert other['lp'] and other['bound'] < first['bound']
    assert len(list((tmp_path / 'bounds').glob('*.json'))) == 2
    files[0].write_text('{"settling')
    assert _bound_of_a_run(tmp_path, 20000.0) == {'bound': first['bound'], 'fresh': None,
                                                  'lp': True}
    assert json.loads(files[0].read_text()) == {'settling_time_s': first['bound']}


def test_a_cache_that_cannot_be_written_is_no_cache(tmp_path):
    blocked = tmp_path / 'file'
    blocked.write_text('not a directory')
    first = _bound_of_a_run(blocked, 20000.0, compare=True)
    assert first['lp'] and first['bound'] == first['fresh'] > 0.0
