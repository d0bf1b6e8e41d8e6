"""The paper's results from the offline runner."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ewb_controller.asmc import ReducedSMC
from ewb_sim.metrics import compute_metrics
from ewb_sim.reproduce import (ETA_MINUS_10_LOSS, ETA_PLUS_10_LOSS,
                                          FULL_SMC_RATE_HZ, PAPER_TABLE1, PAPER_TABLE2,
                                          UNLIMITED_SUPPLY_V)
from ewb_sim.runner import Scenario, constant_demand, simulate
from ewb_sim.spec import RunSpec, run_spec
from ewb_plant.simulator import EWBSimulator


def metrics(**kw):
    trace = run_spec(RunSpec(**kw))
    return trace, compute_metrics(trace)


@pytest.mark.parametrize('mu_p', sorted(PAPER_TABLE1))
@pytest.mark.parametrize('estimator', ('taylor', 'exact'))
def test_table1_step_reference(mu_p, estimator):
    _, m = metrics(reference='step', mu_profile=repr(mu_p), estimator=estimator)
    err = abs(m['mu_error_final'])
    if estimator == 'exact':
        assert err <= 1e-4
    elif mu_p == 0.35:
        assert err <= 1e-5
    else:
        assert err == pytest.approx(PAPER_TABLE1[mu_p][0], abs=2e-4)


@pytest.mark.parametrize('mu_p', sorted(PAPER_TABLE1))
def test_table1_modified_reference(mu_p):
    _, m = metrics(reference='modified', mu_profile=repr(mu_p))
    err = abs(m['mu_error_final'])
    if mu_p == 0.35:
        assert err <= 1e-5
    else:
        assert err == pytest.approx(PAPER_TABLE1[mu_p][1], abs=2e-4)


@pytest.mark.parametrize('mu_p', sorted(PAPER_TABLE2))
@pytest.mark.parametrize('column, eta_p', ((0, ETA_PLUS_10_LOSS), (1, ETA_MINUS_10_LOSS)))
def test_table2_screw_friction_loss(mu_p, column, eta_p):
    _, m = metrics(reference='step', mu_profile=repr(mu_p), eta=eta_p)
    assert abs(m['mu_error_final']) == pytest.approx(PAPER_TABLE2[mu_p][column], abs=2e-4)


@pytest.mark.parametrize('force', (30000.0, 20000.0, 5000.0))
@pytest.mark.parametrize('reference', ('step', 'modified'))
def test_adaptive_smc_is_robust_and_respects_the_supply(params, force, reference):
    """Acceptance 2. The plant's own clipping is lifted so that the controller's command is
    what reaches the plant: a law that asked for more than 12 V would show it here."""
    plant_params = params.replace(supply_voltage_max_V=1e6)
    for mu_p, eta_p in itertools.product((0.2, 0.35, 0.4, 0.6), (0.585, 0.65, 0.715)):
        ctrl = RunSpec(reference=reference).make_controller(params)
        trace = simulate(EWBSimulator(plant_params, mu_p, eta_p), ctrl,
                         constant_demand(force), Scenario(1.0, 1000.0))
        m = compute_metrics(trace)
        case = f'mu_p={mu_p} eta_p={eta_p}'
        assert m['settling_time_s'] is not None and m['settling_time_s'] <= 0.25, case
        assert m['overshoot_pct'] <= 5.0, case
        assert np.max(np.abs(trace.voltage_V)) <= 12.0, case
        assert not m['diverged']
        assert np.all(np.isfinite(trace.mu_hat))


@pytest.mark.parametrize('estimator', ('taylor', 'exact'))
def test_sine_pad_friction_rms_error(estimator):
    """Acceptance 3: the paper reports ~0.025 RMS (Fig 16b)."""
    trace, m = metrics(mu_profile='sine:0.35,0.1,0.5', estimator=estimator, duration_s=3.0)
    assert m['mu_rms_error'] <= 0.025
    assert np.ptp(trace.mu_true[trace.t > 0.5]) > 0.19       # the sine really ran
    late = trace.t > 0.5
    assert np.max(np.abs(trace.clamp_force_N[late] - 30000.0)) < 0.02 * 30000.0


def test_full_model_smc_settles_when_consistent_and_diverges_otherwise():
    """Acceptance 4 (Fig 2). 50 kHz: the law inverts the 1.6 kHz wedge mode."""
    _, ok = metrics(controller='full-smc', reference='step', mu_profile='0.35',
                    duration_s=0.5, rate_hz=FULL_SMC_RATE_HZ)
    assert not ok['diverged'] and ok['settling_time_s'] is not None
    assert ok['settling_time_s'] <= 0.3 and ok['max_abs_voltage_V'] <= 12.0
    trace, bad = metrics(controller='full-smc', reference='step', mu_profile='0.4',
                         duration_s=0.5, rate_hz=FULL_SMC_RATE_HZ,
                         supply_limit_V=UNLIMITED_SUPPLY_V)
    assert bad['diverged'] and bad['settling_time_s'] is None
    assert trace.t[-1] < 0.1                     # diverged in an instant, as the paper says
    # With the 12 V supply it cannot grow without bound, but it leaves the surface and fails.
    trace12, m12 = metrics(controller='full-smc', reference='step', mu_profile='0.4',
                           duration_s=0.5, rate_hz=FULL_SMC_RATE_HZ)
    assert m12['settling_time_s'] is None
    s = np.abs(trace12.sliding_variable)
    assert s[-5000:].max() > 10 * s[0]


MU_PI = (0.2, 0.3, 0.35, 0.4, 0.5, 0.6)


@pytest.fixture(scope='module')
def pi_and_asmc():
    rows = {}
    for mu in MU_PI:
        rows[mu] = {c: metrics(controller=c, reference='step', mu_profile=repr(mu))[1]
                    for c in ('pi', 'asmc')}
    return rows


def test_pi_baseline_uses_the_adaptive_smcs_energy_at_mu_c(pi_and_asmc):
    e = pi_and_asmc[0.35]
    assert e['pi']['input_energy_J'] == pytest.approx(e['asmc']['input_energy_J'], rel=0.05)


def test_pi_overshoot_grows_with_mu_and_spreads_more_than_the_adaptive_smcs(pi_and_asmc):
    """Acceptance 5 (Fig 6 against Fig 7)."""
    pi = [pi_and_asmc[mu]['pi']['overshoot_pct'] for mu in MU_PI]
    asmc = [pi_and_asmc[mu]['asmc']['overshoot_pct'] for mu in MU_PI]
    assert all(b > a for a, b in zip(pi, pi[1:])), pi
    assert max(asmc) - min(asmc) < max(pi) - min(pi)
    assert all(pi_and_asmc[mu]['pi']['settling_time_s'] is not None for mu in MU_PI)


def test_non_adaptive_smc_keeps_mu_c_and_misses_the_force_when_mu_differs(params):
    """eq 44 without adaptation: theta_d from mu_c, so the clamp force is off when mu_p != mu_c."""
    trace, m = metrics(controller='smc', mu_profile='0.6')
    assert np.all(trace.mu_hat == pytest.approx(0.35))
    assert abs(m['steady_state_error_N']) > 100.0
    _, m2 = metrics(controller='asmc', mu_profile='0.6')
    assert abs(m2['steady_state_error_N']) < abs(m['steady_state_error_N'])


def test_mu_estimate_stays_inside_its_bounds(params):
    """A demand far outside the model (mu_p 1.2) must not push mu-hat past the configured bound."""
    from ewb_controller.asmc import SMCConfig
    ctrl = ReducedSMC(params, SMCConfig(pad_mu_min=0.1, pad_mu_max=0.8))
    trace = simulate(EWBSimulator(params, 1.2), ctrl, constant_demand(30000.0),
                     Scenario(1.0, 1000.0))
    assert np.all((trace.mu_hat >= 0.1 - 1e-9) & (trace.mu_hat <= 0.8 + 1e-9))
    assert np.all(np.isfinite(trace.voltage_V))
