"""mu estimators (eq 52-62) and the exact inversion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ewb_controller.estimator import ExactMuEstimator, TaylorMuEstimator, make_estimator
from ewb_plant.model import clamp_force_for_motor_angle, k_drive, reduced_coefficients


def test_both_start_at_the_expansion_origin(params):
    for est in (TaylorMuEstimator(params), ExactMuEstimator(params)):
        assert est.mu_from_q(est.q_origin) == pytest.approx(0.35, abs=1e-12)


@pytest.mark.parametrize('mu_p', (0.2, 0.3, 0.4, 0.6, 0.8))
def test_taylor_error_is_the_linearisation_error(params, mu_p):
    """With q-hat = q(mu_p), the Taylor map's error has the closed form
    K_C t (mu_p - mu_0)^2 / (K_D(mu_p) + K_A) (derived from eq 54-58)."""
    est = TaylorMuEstimator(params)
    q_true = reduced_coefficients(params, mu_p).q
    expected = (params.caliper_stiffness_N_m * params.tan_alpha * (mu_p - 0.35) ** 2
                / (k_drive(params, mu_p) + params.axial_stiffness_N_m))
    assert est.mu_from_q(q_true) - mu_p == pytest.approx(expected, rel=1e-6)


def test_taylor_map_is_the_integral_of_eq62(params):
    """Integrating eq 62 along a q-hat trajectory gives the algebraic Taylor map."""
    est = TaylorMuEstimator(params)
    p = params
    t = p.tan_alpha
    kc_t = p.caliper_stiffness_N_m * t
    gain = -(1 / kc_t) * (kc_t * (t - 0.35) + p.axial_stiffness_N_m) ** 2 / (
        est.ell * p.axial_stiffness_N_m ** 2)                   # eq 62
    q = est.q_origin + np.cumsum(np.r_[0.0, np.sin(np.linspace(0, 9, 400)) * 3.0])
    mu = 0.35 + gain * (q - q[0])                               # eq 62 integrated exactly
    np.testing.assert_allclose([est.mu_from_q(v) for v in q], mu, rtol=1e-12)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.floats(min_value=0.0, max_value=1.5))
def test_exact_estimator_inverts_eq52_53(params, mu):
    est = ExactMuEstimator(params)
    assert est.mu_from_q(est.q_from_mu(mu)) == pytest.approx(mu, abs=1e-9)
    assert est.mu_from_q(reduced_coefficients(params, mu).q) == pytest.approx(mu, abs=1e-9)


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(st.floats(min_value=0.0, max_value=1.5))
def test_taylor_q_from_mu_is_its_inverse(params, mu):
    est = TaylorMuEstimator(params)
    assert est.mu_from_q(est.q_from_mu(mu)) == pytest.approx(mu, abs=1e-9)


def test_force_estimate_is_eq35_with_k_drive_hat(params):
    est = ExactMuEstimator(params)
    q = reduced_coefficients(params, 0.5).q
    assert est.clamp_force_estimate(q, 60.0) == pytest.approx(
        clamp_force_for_motor_angle(params, k_drive(params, 0.5), 60.0), rel=1e-9)


def test_unknown_estimator_is_named():
    with pytest.raises(ValueError, match="estimator='kalman'"):
        make_estimator('kalman', None)


@pytest.mark.parametrize('cls', (TaylorMuEstimator, ExactMuEstimator))
def test_over_arrays_each_scenario_has_its_own_design_and_the_float_numbers(params, cls):
    """Built from N designs, every map takes and gives (N,) arrays, element j exactly what the
    estimator of design j alone gives for floats; past f -> K_A the exact K_D-hat is infinite
    for that scenario only."""
    designs = [params.replace(caliper_stiffness_N_m=kc, pad_mu_nominal=mu0)
               for kc, mu0 in ((2.0e7, 0.35), (1.6e7, 0.3), (2.4e7, 0.4), (2.0e7, 0.2))]
    batch = cls(designs)
    singles = [cls(p) for p in designs]
    assert np.array_equal(batch.q_origin, [e.q_origin for e in singles])
    mu = np.array([0.2, 0.45, 0.6, 0.35])
    q = np.array([e.q_from_mu(m) for e, m in zip(singles, mu)])
    q[3] = 2.0 * batch.ell[3] * params.axial_stiffness_N_m       # beyond f -> K_A
    theta = np.array([10.0, 30.0, 64.8, 5.0])
    for name, args in (('q_from_mu', (mu,)), ('k_drive_from_q', (q,)), ('mu_from_q', (q,)),
                       ('clamp_force_estimate', (q, theta))):
        got = getattr(batch, name)(*args)
        want = [getattr(e, name)(*(float(a[j]) for a in args)) for j, e in enumerate(singles)]
        assert got.shape == (4,)
        assert np.array_equal(got, want, equal_nan=True), name
    if cls is ExactMuEstimator:
        k_drive = batch.k_drive_from_q(q)
        assert np.isinf(k_drive[3]) and np.isfinite(k_drive[:3]).all()
