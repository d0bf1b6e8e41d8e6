"""The actuator effects beyond the paper: each off by default, each acting when on, and the
integration of the nonlinear ones against solve_ivp."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources

import numpy as np
import pytest
import yaml
from scipy.integrate import quad, solve_ivp

from ewb_controller.base import Measurement
from ewb_controller.factory import make_controller
from ewb_plant.actuator import EffectArrays, caliper_force
from ewb_plant.discretize import zoh_discretize
from ewb_plant.model import full_model
from ewb_plant.params import EFFECT_KEYS, PHYSICAL_KEYS, EWBParams, ParameterError, load_params
from ewb_plant.simulator import EWBSimulator
from ewb_sim.runner import Scenario, constant_demand, simulate

DT = 1e-3


def _volts(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.uniform(-12, 12, n)
    v[: n // 2] = np.abs(v[: n // 2])          # build up clamp force, then release and push
    v[int(0.7 * n):int(0.8 * n)] = -12.0
    return v


def _closed_loop(params, mu=0.35, force=30000.0, duration=0.5, design=None,
                 reference='modified'):
    plant = EWBSimulator(params, mu)
    law = make_controller('asmc', design or params, period_s=DT, reference=reference)
    return simulate(plant, law, constant_demand(force), Scenario(duration, 1000.0)), plant


# -- off by default ---------------------------------------------------------------------------
def test_every_effect_is_off_in_the_shipped_file_and_by_default(params, tmp_path):
    assert params.effects_on == ()
    defaults = {f.name: f.default for f in dataclasses.fields(EWBParams) if f.name in EFFECT_KEYS}
    assert {k: getattr(params, k) for k in EFFECT_KEYS} == defaults
    # The file lists each effect key (so it documents them), and a file of the paper's keys
    # only (today's files) loads to the same parameters.
    shipped = yaml.safe_load(resources.files('ewb_plant').joinpath(
        'config', 'ewb_nominal.yaml').read_text())
    assert set(EFFECT_KEYS) <= set(shipped)
    paper_only = tmp_path / 'paper.yaml'
    paper_only.write_text(yaml.safe_dump({k: shipped[k] for k in PHYSICAL_KEYS}))
    assert load_params(paper_only) == params


def test_with_every_effect_off_the_plant_is_the_exact_zoh_bit_for_bit(params):
    sim = EWBSimulator(params, 0.6)
    model = full_model(params, 0.6)
    d = zoh_discretize(model.A, model.B, DT)
    x = np.zeros(5)
    for u in _volts(200):
        s = sim.step(float(u), DT)
        uc = min(max(float(u), -12.0), 12.0)
        energy = uc * float(d.Aint[4] @ x + d.Bint[4, 0] * uc)
        x = d.Ad @ x + d.Bd[:, 0] * uc
        assert np.array_equal(sim.state, x)
        assert s.step_energy_J == energy and s.voltage_applied_V == uc
        assert sim.measurement() == (float(x[2]), float(x[3]))
        assert s.clamp_force_N == params.caliper_stiffness_N_m * params.tan_alpha * x[0]
    assert not sim.has_supply_model and sim.supply_voltage_V == params.supply_voltage_max_V


# -- each effect acts -------------------------------------------------------------------------
def test_encoder_reports_whole_counts_and_a_differenced_rate(params):
    counts = 1024
    step = 2 * math.pi / counts
    sim = EWBSimulator(params.replace(encoder_counts_per_rev=counts), 0.35)
    truth, angle, rate = [], [], []
    for u in _volts(300)[:150]:
        sim.step(float(u), DT)
        truth.append(sim.state[2])
        a, w = sim.measurement()
        angle.append(a)
        rate.append(w)
    truth, angle, rate = map(np.array, (truth, angle, rate))
    k = angle / step
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)       # whole counts
    assert np.all((truth - angle >= -1e-12) & (truth - angle < step))   # floor
    assert np.max(np.abs(truth - angle)) > 0.5 * step              # the quantisation shows
    np.testing.assert_allclose(rate[1:], np.diff(angle) / DT, rtol=1e-12, atol=1e-9)
    # and the law never sees the exact rate
    exact = EWBSimulator(params, 0.35)
    omegas = []
    for u in _volts(300)[:150]:
        exact.step(float(u), DT)
        omegas.append(exact.measurement()[1])
    assert np.max(np.abs(np.array(omegas) - rate)) > 1.0


def test_rate_filter_is_the_documented_first_order_lowpass(params):
    fc = 200.0
    sim = EWBSimulator(params.replace(encoder_counts_per_rev=4096,
                                      encoder_rate_filter_hz=fc), 0.35)
    raw = EWBSimulator(params.replace(encoder_counts_per_rev=4096), 0.35)
    a = 1.0 - math.exp(-2 * math.pi * fc * DT)
    filtered = 0.0
    for u in _volts(100):
        sim.step(float(u), DT)
        raw.step(float(u), DT)
        filtered += a * (raw.measurement()[1] - filtered)
        assert sim.measurement()[1] == pytest.approx(filtered, rel=1e-12, abs=1e-9)
        assert sim.measurement()[0] == raw.measurement()[0]


def test_encoder_noise_is_seeded_and_has_its_standard_deviation(params):
    sigma = 2e-3

    def readings(seed):
        sim = EWBSimulator(params.replace(encoder_noise_rad=sigma, encoder_noise_seed=seed),
                           0.35)
        out = []
        for u in _volts(2000, seed=5) * 0.2:
            sim.step(float(u), DT)
            out.append((sim.measurement()[0], sim.state[2]))
        return np.array(out)
    a, b, c = readings(7), readings(7), readings(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:, 0], c[:, 0])
    err = a[:, 0] - a[:, 1]
    assert abs(np.mean(err)) < 4 * sigma / math.sqrt(len(err))
    assert np.std(err) == pytest.approx(sigma, rel=0.1)


@pytest.mark.parametrize('delay', [1, 3])
def test_measurement_delay_is_whole_periods(params, delay):
    fx = dict(encoder_counts_per_rev=2048)
    now = EWBSimulator(params.replace(**fx), 0.35)
    late = EWBSimulator(params.replace(measurement_delay_periods=delay, **fx), 0.35)
    history = [now.measurement()]
    for k, u in enumerate(_volts(60)):
        now.step(float(u), DT)
        late.step(float(u), DT)
        history.append(now.measurement())
        assert late.measurement() == history[max(0, len(history) - 1 - delay)]
    assert np.array_equal(now.state, late.state)


def test_contact_keeps_the_clamp_force_a_push_and_the_gap_delays_it(params):
    down = np.concatenate([np.full(100, 6.0), np.full(300, -12.0)])
    free = EWBSimulator(params, 0.35)
    contact = EWBSimulator(params.replace(pad_contact=True), 0.35)
    f_free = np.array([free.step(float(u), DT).clamp_force_N for u in down])
    f_contact = np.array([contact.step(float(u), DT).clamp_force_N for u in down])
    assert f_free.min() < -50000.0           # the paper's linear caliper pulls
    assert f_contact.min() >= 0.0
    assert np.all(f_contact[f_free < 0] == 0.0)
    gap = 2e-5
    gapped = EWBSimulator(params.replace(pad_contact=True, pad_gap_m=gap), 0.35)
    f_gap, pad = [], []
    for u in down[:100]:
        f_gap.append(gapped.step(float(u), DT).clamp_force_N)
        pad.append(gapped.state[0] * params.tan_alpha)
    f_gap, pad = np.array(f_gap), np.array(pad)
    assert np.all(f_gap[pad <= gap] == 0.0) and f_gap.max() > 0
    np.testing.assert_allclose(f_gap[pad > gap], params.caliper_stiffness_N_m
                               * (pad[pad > gap] - gap), rtol=1e-12)


def test_progressive_stiffness_follows_the_table(params):
    table = [[0.0, 1.0e7], [20000.0, 2.5e7], [40000.0, 3.0e7]]
    p = params.replace(caliper_stiffness_table=table, pad_contact=True)
    fx = EffectArrays.from_params([p])

    def stiffness(f):
        return float(np.interp(f, [r[0] for r in table], [r[1] for r in table]))
    for force in (1000.0, 15000.0, 20000.0, 35000.0, 55000.0):
        compression, _ = quad(lambda f: 1.0 / stiffness(f), 0.0, force, points=[20000.0],
                              epsabs=1e-14, epsrel=1e-12, limit=200)
        x_w = compression / params.tan_alpha
        assert caliper_force(np.array([x_w]), fx)[0] == pytest.approx(force, rel=1e-9)
    # In closed loop: the plant stiffens, the law's design K_C stays: the force comes out
    # different from the linear caliper's at the same demand.
    trace, _ = _closed_loop(p, design=params)
    linear, _ = _closed_loop(params)
    assert abs(trace.clamp_force_N[-1] - linear.clamp_force_N[-1]) > 1000.0


def test_current_limit_holds_in_closed_loop(params):
    limit = 4.0
    free, _ = _closed_loop(params)
    assert np.max(np.abs(free.current_A)) > 2 * limit
    limited, plant = _closed_loop(params.replace(motor_current_limit_A=limit))
    assert np.max(np.abs(limited.current_A)) <= limit * (1 + 1e-9)
    assert np.max(np.abs(limited.current_A)) > 0.99 * limit
    # The law does not know the limit: it reads the lag as friction (mu-hat swings, the force
    # with it; README, campaign section).
    assert np.max(np.abs(limited.clamp_force_N - free.clamp_force_N)) > 1000.0


def test_supply_sags_with_current_and_the_law_saturates_at_the_measured_supply(params):
    emf, rs = 10.0, 0.05
    p = params.replace(supply_emf_V=emf, supply_resistance_ohm=rs)
    plant = EWBSimulator(p, 0.35)
    law = make_controller('asmc', params, period_s=DT, reference='step')
    assert plant.has_supply_model and plant.supply_voltage_V == emf
    buses, commands, applied, currents = [], [], [], []
    for k in range(300):
        theta, omega = plant.measurement()
        bus = plant.supply_voltage_V
        out = law.update(k * DT, Measurement(theta, omega, supply_voltage_V=bus), 30000.0)
        i0 = plant.state[4]
        s = plant.step(out.voltage_V, DT)
        buses.append(bus)
        commands.append(out.voltage_V)
        applied.append(s.voltage_applied_V)
        currents.append(i0)
    buses, commands, applied = map(np.array, (buses, commands, applied))
    assert buses.min() < emf - 0.5 and buses.max() <= emf + rs * np.max(np.abs(currents))
    assert np.all(np.abs(commands) <= buses + 1e-12)         # the law follows the measurement
    assert np.max(np.abs(applied)) <= emf and np.max(applied) > 0.9 * (emf - 0.6)


def test_supply_sag_profile_limits_the_applied_voltage(params):
    profile = [[0.0, 12.0], [0.05, 12.0], [0.06, 8.0], [0.2, 8.0], [0.21, 12.0]]
    trace, plant = _closed_loop(params.replace(supply_emf_profile=profile), duration=0.4,
                                reference='step')
    t, u = trace.t, np.abs(trace.voltage_V)
    dip = (t >= 0.06) & (t + DT <= 0.2)
    assert u[dip].max() <= 8.0 + 1e-12 and u[t < 0.05].max() > 11.9
    assert plant.supply_voltage_V == 12.0


def test_runner_passes_the_measured_supply_to_the_law(params):
    low = params.replace(supply_emf_V=7.0, supply_resistance_ohm=0.02)
    trace, _ = _closed_loop(low, duration=0.3)

    def manual(with_supply: bool):
        plant = EWBSimulator(low, 0.35)
        law = make_controller('asmc', params, period_s=DT)
        mu_hat, volts = [], []
        for k in range(300):
            bus = plant.supply_voltage_V if with_supply else math.nan
            out = law.update(k * DT, Measurement(*plant.measurement(), supply_voltage_V=bus),
                             30000.0)
            volts.append(plant.step(out.voltage_V, DT).voltage_applied_V)
            mu_hat.append(out.pad_mu_hat)
        return np.array(volts), np.array(mu_hat)
    volts, mu_hat = manual(True)
    np.testing.assert_array_equal(trace.voltage_V, volts)
    np.testing.assert_array_equal(trace.mu_hat, mu_hat)
    # Saturating at a constant 12 V instead, the law would adapt on commands it never got.
    _, mu_hat_blind = manual(False)
    assert np.max(np.abs(mu_hat_blind - mu_hat)) > 1e-4


# -- integration of the nonlinear effects against solve_ivp ------------------------------------
def _reference(p: EWBParams, mu: float, volts: np.ndarray, tau: float | None = None):
    """An 8th-order Runge-Kutta (DOP853, rtol 1e-10) on the nonlinear ODE, the voltage held per
    period (Radau at the same tolerance gave the same figures at 10-15x the CPU); with ``tau`` a
    continuous current loop of time constant tau keeps |i| <= the limit."""
    model = full_model(p, mu)
    fx = EffectArrays.from_params([p])
    t = p.tan_alpha

    def f(_, z, u):
        x = z[:5]
        force = caliper_force(np.array([x[0]]), fx)[0]
        extra = (mu - t) * (force - p.caliper_stiffness_N_m * t * x[0])
        if tau:
            lim, L = p.motor_current_limit_A, p.motor_inductance_H
            back = p.motor_torque_constant_N_m_A * x[3]
            hi = p.motor_resistance_ohm * lim + back + L * (lim - x[4]) / tau
            lo = -p.motor_resistance_ohm * lim + back + L * (-lim - x[4]) / tau
            u = min(max(u, lo), hi)
            u = min(max(u, -p.supply_voltage_max_V), p.supply_voltage_max_V)
        dx = model.A @ x + model.B[:, 0] * u
        dx[1] += extra / p.wedge_mass_kg
        return np.r_[dx, u * x[4]]
    z = np.zeros(6)
    forces, currents = [], []
    for u in volts:
        sol = solve_ivp(f, (0, DT), z, method='DOP853', rtol=1e-10, args=(float(u),),
                        atol=[1e-15, 1e-12, 1e-10, 1e-8, 1e-9, 1e-10])
        z = sol.y[:, -1]
        forces.append(caliper_force(np.array([z[0]]), fx)[0])
        currents.append(z[4])
    return np.array(forces), z[5], np.array(currents)


def _plant_run(p: EWBParams, mu: float, volts: np.ndarray):
    sim = EWBSimulator(p, mu)
    out = [sim.step(float(u), DT) for u in volts]
    return (np.array([s.clamp_force_N for s in out]), sum(s.step_energy_J for s in out),
            np.array([s.motor_current_A for s in out]))


@pytest.mark.parametrize('effects', [
    {'pad_contact': True, 'pad_gap_m': 2e-5},
    {'pad_contact': True, 'caliper_stiffness_table': [[0, 1.2e7], [20000, 2.4e7], [40000, 3e7]]},
], ids=['contact-gap', 'contact-table'])
@pytest.mark.parametrize('mu', [0.2, 0.6])
def test_nonlinear_caliper_integration_against_solve_ivp(params, effects, mu, report):
    volts = _volts(50)
    p = params.replace(**effects)
    f_ref, e_ref, _ = _reference(p, mu, volts)
    f_sim, e_sim, _ = _plant_run(p, mu, volts)
    assert f_sim.min() >= 0.0 and np.any(f_ref == 0.0) == np.any(f_sim == 0.0)
    err = np.max(np.abs(f_sim - f_ref)) / np.max(np.abs(f_ref))
    report(f'nonlinear caliper {list(effects)} mu {mu}: {p.plant_substeps} sub-steps, '
           f'max |dF_N| {err:.2e} of peak, energy {abs(e_sim - e_ref) / abs(e_ref):.1e}')
    assert err < 1e-5
    assert e_sim == pytest.approx(e_ref, rel=1e-5)


def test_current_limit_against_a_continuous_current_loop(params, report):
    p = params.replace(motor_current_limit_A=8.0)
    volts = _volts(40)
    h = DT / p.plant_substeps
    f_ref, _, i_ref = _reference(p, 0.35, volts, tau=h)
    f_sim, _, i_sim = _plant_run(p, 0.35, volts)
    assert np.max(np.abs(i_sim)) <= 8.0 * (1 + 1e-9)
    err = np.max(np.abs(f_sim - f_ref)) / np.max(np.abs(f_ref))
    report(f'current limit 8 A: max |dF_N| {err:.2e} of peak against a continuous current '
           f'loop (tau = one sub-step)')
    assert err < 0.02


# -- refused values ---------------------------------------------------------------------------
@pytest.mark.parametrize('field, value, reason', [
    ('encoder_counts_per_rev', -4096, '>= 0'),
    ('encoder_counts_per_rev', 10.5, 'whole number'),
    ('measurement_delay_periods', -1, '>= 0'),
    ('pad_contact', 'yes', 'true or false'),
    ('pad_gap_m', 1e-4, 'needs pad_contact'),
    ('motor_current_limit_A', float('nan'), 'finite'),
    ('supply_resistance_ohm', -0.1, '>= 0'),
    ('caliper_stiffness_table', [[100.0, 1e7]], 'F_N = 0'),
    ('caliper_stiffness_table', [[0.0, 1e7], [0.0, 2e7]], 'increase'),
    ('caliper_stiffness_table', [[0.0, -1e7]], '> 0'),
    ('supply_emf_profile', [[0.0, 12.0], [0.1, 0.0]], '> 0'),
    ('plant_substeps', 0, '>= 1'),
])
def test_bad_effect_values_are_refused_by_name(params, field, value, reason):
    with pytest.raises(ParameterError) as info:
        params.replace(**{field: value})
    assert info.value.field == field and reason in str(info.value)
