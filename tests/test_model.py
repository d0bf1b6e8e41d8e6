"""The paper's models against its printed equations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ewb_plant.model import (clamp_force_for_motor_angle, full_model, k_drive,
                             motor_angle_for_clamp_force, output_derivative_coefficients,
                             reduced_coefficients, reduced_model)
from ewb_plant.simulator import EWBSimulator

MUS = (0.2, 0.35, 0.4, 0.6)
ETAS = (0.585, 0.65, 0.715)


def printed_A(p, mu, eta):
    """eq 13 as printed, with erratum 2 (a2 = L/2pi), written out entry by entry."""
    t = math.tan(math.radians(p.wedge_angle_deg))
    a1 = (mu - t) * t * p.caliper_stiffness_N_m - p.axial_stiffness_N_m
    a2 = p.screw_lead_m / (2 * math.pi)
    a3 = p.screw_lead_m / (2 * math.pi * p.motor_inertia_kg_m2 * eta)
    a4 = p.screw_lead_m ** 2 / (4 * math.pi ** 2 * p.motor_inertia_kg_m2 * eta)
    KA, DA, mw = p.axial_stiffness_N_m, p.axial_damping_N_s_m, p.wedge_mass_kg
    J, k, R, Lm, d = (p.motor_inertia_kg_m2, p.motor_torque_constant_N_m_A,
                      p.motor_resistance_ohm, p.motor_inductance_H, p.motor_damping_N_m_s_rad)
    return np.array([
        [0, 1, 0, 0, 0],
        [a1 / mw, -DA / mw, a2 * KA / mw, a2 * DA / mw, 0],
        [0, 0, 0, 1, 0],
        [a3 * KA, a3 * DA, -a4 * KA, -a4 * DA - d / J, k / J],
        [0, 0, 0, -k / Lm, -R / Lm]])


@pytest.mark.parametrize('mu', MUS)
@pytest.mark.parametrize('eta', ETAS)
def test_full_model_matches_eq13_with_errata(params, mu, eta):
    m = full_model(params, mu, eta)
    np.testing.assert_allclose(m.A, printed_A(params, mu, eta), rtol=1e-14, atol=0)
    np.testing.assert_array_equal(m.B[:, 0], [0, 0, 0, 0, 1 / params.motor_inductance_H])
    np.testing.assert_allclose(m.C[0], [params.caliper_stiffness_N_m * params.tan_alpha,
                                        0, 0, 0, 0], rtol=1e-15)
    # docs/design.md section 2: A21 error of order 1e5 for mu 0.35 -> 0.4.
    if mu == 0.4:
        da21 = m.A[1, 0] - full_model(params, 0.35, eta).A[1, 0]
        assert 1e5 <= abs(da21) < 1e6


@pytest.mark.parametrize('mu', MUS)
@pytest.mark.parametrize('eta', ETAS)
def test_full_models_static_limit_is_the_reduced_model(params, mu, eta):
    full = full_model(params, mu, eta)
    red = reduced_model(params, mu, eta)
    # DC gain volts -> clamp force.
    assert full.dc_gain() == pytest.approx(red.dc_gain(), rel=1e-9)
    x = -np.linalg.solve(full.A, full.B[:, 0] * 1.0)
    kd = k_drive(params, mu)
    ka = params.axial_stiffness_N_m
    # eq 35: x_w / theta_M.
    assert x[0] / x[2] == pytest.approx(ka / (kd + ka) * params.screw_lead_m / (2 * math.pi),
                                        rel=1e-9)
    # eq 37 at rest: q theta = r u.
    c = reduced_coefficients(params, mu, eta)
    assert c.q * x[2] == pytest.approx(c.r * 1.0, rel=1e-9)
    # eq 41 inverts eq 35 + 5.
    force = full.C[0] @ x
    assert motor_angle_for_clamp_force(params, kd, force) == pytest.approx(x[2], rel=1e-9)
    assert clamp_force_for_motor_angle(params, kd, x[2]) == pytest.approx(force, rel=1e-9)


@pytest.mark.parametrize('mu', (0.2, 0.35, 0.6))
def test_steady_state_self_reinforcement(params, mu):
    """F_N = F_M / (tan(alpha) - mu) at rest (section 2.1)."""
    m = full_model(params, mu)
    x = -np.linalg.solve(m.A, m.B[:, 0] * 3.0)
    lead = params.screw_lead_m / (2 * math.pi)
    f_m = params.axial_stiffness_N_m * (x[2] * lead - x[0])
    f_n = m.C[0] @ x
    assert f_n == pytest.approx(f_m / (params.tan_alpha - mu), rel=1e-9)


def printed_g_h(A):
    """eq 15 and eq 21 exactly as printed (1-based indices)."""
    a = lambda i, j: A[i - 1, j - 1]  # noqa: E731
    h = [a(2, 1) * a(2, 2) + a(2, 4) * a(4, 1),
         a(2, 1) + a(2, 2) ** 2 + a(2, 4) * a(4, 2),
         a(2, 2) * a(2, 3) + a(2, 4) * a(4, 3),
         a(2, 2) * a(2, 4) + a(2, 3) + a(2, 4) * a(4, 4),
         a(2, 4) * a(4, 5)]
    g = [a(2, 1) ** 2 + a(2, 1) * a(2, 2) ** 2 + a(2, 1) * a(2, 4) * a(4, 2)
         + a(2, 2) * a(2, 4) * a(4, 1) + a(2, 3) * a(4, 1) + a(2, 4) * a(4, 1) * a(4, 4),
         2 * a(2, 1) * a(2, 2) + a(2, 4) * a(4, 1) + a(2, 2) ** 3
         + 2 * a(2, 2) * a(2, 4) * a(4, 2) + a(2, 3) * a(4, 2) + a(2, 4) * a(4, 2) * a(4, 4),
         a(2, 1) * a(2, 3) + a(2, 2) ** 2 * a(2, 3) + a(2, 3) * a(2, 4) * a(4, 2)
         + a(2, 2) * a(2, 4) * a(4, 3) + a(2, 3) * a(4, 3) + a(2, 4) * a(4, 3) * a(4, 4),
         a(2, 1) * a(2, 4) + a(2, 2) ** 2 * a(2, 4) + a(2, 4) ** 2 * a(4, 2)
         + a(2, 2) * a(2, 3) + a(2, 4) * a(4, 3) + a(2, 2) * a(2, 4) * a(4, 4)
         + a(2, 3) * a(4, 4) + a(2, 4) * a(4, 4) ** 2 + a(2, 4) * a(4, 5) * a(5, 4),
         a(2, 2) * a(2, 4) * a(4, 5) + a(2, 3) * a(4, 5) + a(2, 4) * a(4, 4) * a(4, 5)
         + a(2, 4) * a(4, 5) * a(5, 5)]
    return np.array(g), np.array(h), a(2, 4) * a(4, 5)


@pytest.mark.parametrize('mu', MUS)
def test_g_and_h_from_matrix_powers_equal_the_printed_eq15_eq21(params, mu):
    m = full_model(params, mu)
    rows, input_row, g6_per_volt = output_derivative_coefficients(m)
    g, h, g6 = printed_g_h(m.A)
    np.testing.assert_allclose(rows[3], h, rtol=1e-12)
    np.testing.assert_allclose(rows[4], g, rtol=1e-10)
    np.testing.assert_array_equal(input_row[:3], 0.0)      # relative degree 4
    assert g6 > 0
    assert g6_per_volt == pytest.approx(g6 * m.B[4, 0], rel=1e-14)   # u = B51 u_M (eq 14)
    np.testing.assert_allclose(rows[2], m.A[1], rtol=0)    # x_w'' row (eq 20)


@pytest.mark.parametrize('mu', (0.2, 0.6))
def test_exact_zoh_against_an_8th_order_runge_kutta_on_a_random_voltage_sequence(params, mu):
    rng = np.random.default_rng(7)
    dt = 1e-3
    volts = rng.uniform(-12, 12, size=150)
    volts[:60] = np.abs(volts[:60])          # build some clamp force first
    sim = EWBSimulator(params, mu)
    model = full_model(params, mu)
    x = np.zeros(6)                          # 5 states + integral of u*i
    forces_zoh, forces_ref, energy_zoh = [], [], 0.0
    for u in volts:
        s = sim.step(float(u), dt)
        energy_zoh += s.step_energy_J
        forces_zoh.append(s.clamp_force_N)

        def f(t, z, u=u):
            dz = np.empty(6)
            dz[:5] = model.A @ z[:5] + model.B[:, 0] * u
            dz[5] = u * z[4]
            return dz
        # DOP853: an integrator of its own, and 14x cheaper here than Radau at the same
        # tolerance (which agreed with the step to 7e-14, DOP853 to 7e-12).
        sol = solve_ivp(f, (0, dt), x, method='DOP853', rtol=1e-10,
                        atol=[1e-15, 1e-12, 1e-10, 1e-8, 1e-9, 1e-10])
        x = sol.y[:, -1]
        forces_ref.append(model.C[0] @ x[:5])
    forces_zoh, forces_ref = np.array(forces_zoh), np.array(forces_ref)
    scale = np.max(np.abs(forces_ref))
    assert scale > 1000.0
    assert np.max(np.abs(forces_zoh - forces_ref)) <= 1e-6 * scale
    assert energy_zoh == pytest.approx(x[5], rel=1e-6)


def test_power_stage_clips_and_refuses_non_finite_voltage(params):
    sim = EWBSimulator(params, 0.35)
    assert sim.step(40.0, 1e-3).voltage_applied_V == 12.0
    assert sim.step(-40.0, 1e-3).voltage_applied_V == -12.0
    before = sim.state.copy()
    for bad in (float('nan'), float('inf')):
        with pytest.raises(ValueError, match='voltage'):
            sim.step(bad, 1e-3)
    np.testing.assert_array_equal(sim.state, before)


def test_open_loop_unstable_above_tan_alpha(params):
    """Above tan(alpha) the wedge self-locks: the reduced model has a positive pole."""
    stable = np.linalg.eigvals(reduced_model(params, 0.35).A)
    unstable = np.linalg.eigvals(reduced_model(params, 0.6).A)
    assert np.all(stable.real < 0) and np.any(unstable.real > 0)
    assert np.any(np.linalg.eigvals(full_model(params, 0.6).A).real > 0)


def test_state_shape_errors_name_the_expected_length(params):
    m = full_model(params, 0.35)
    with pytest.raises(ValueError, match='length 5'):
        m.dynamics(0.0, np.zeros(4), 0.0)
    with pytest.raises(ValueError, match='length 5'):
        EWBSimulator(params).reset(np.zeros(3))
