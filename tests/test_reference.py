"""Reference shaping (section 6.3, Fig 13)."""

from __future__ import annotations

import numpy as np
import pytest

from ewb_controller.reference import ModifiedReference, StepReference


def sample(ref, times, demand):
    out = [ref.update(t, demand(t)) for t in times]
    return (np.array([o.value for o in out]), np.array([o.rate for o in out]),
            np.array([o.accel for o in out]))


def test_step_reference_is_the_demand():
    r = StepReference()
    s = r.update(0.0, 30000.0)
    assert (s.value, s.rate, s.accel) == (30000.0, 0.0, 0.0)


def test_modified_reference_reaches_the_demand_in_its_rise_time_smoothly():
    dt = 1e-4
    t = np.arange(0, 0.4, dt)
    v, r, a = sample(ModifiedReference(0.2), t, lambda _: 30000.0)
    assert v[0] == 0.0 and r[0] == 0.0 and a[0] == 0.0
    assert v[int(0.2 / dt)] == pytest.approx(30000.0, abs=1e-6)
    assert np.all(v[t >= 0.2] == pytest.approx(30000.0, abs=1e-6))
    assert np.all(np.diff(v) >= -1e-9)                      # monotone, no overshoot
    assert r.max() == pytest.approx(1.875 * 30000.0 / 0.2, rel=1e-3)   # finite slew
    # rate and accel are the derivatives of value and rate, and continuous
    np.testing.assert_allclose(np.gradient(v, dt)[5:-5], r[5:-5], atol=30000.0 / 0.2 * 2e-3)
    np.testing.assert_allclose(np.gradient(r, dt)[5:-5], a[5:-5], atol=30000.0 / 0.04 * 3e-2)
    # Continuous: per-sample change bounded by the quintic's peak jerk 60 F/T^3 times dt
    # (a jump would be of the order of the peak acceleration, ~200x more).
    assert np.max(np.abs(np.diff(a))) <= 60 * 30000.0 / 0.2 ** 3 * dt * 1.001


def test_a_new_demand_mid_transition_keeps_value_rate_and_accel_continuous():
    dt = 1e-4
    t = np.arange(0, 0.5, dt)
    v, r, a = sample(ModifiedReference(0.2), t, lambda t: 30000.0 if t < 0.1 else 10000.0)
    k = int(0.1 / dt)
    # A jump would be of the order of each quantity's peak; a continuous curve moves by ~dt/T.
    for x in (v, r, a):
        assert abs(x[k] - x[k - 1]) <= 0.01 * np.max(np.abs(x))
        assert abs(x[k + 1] - x[k]) <= 0.01 * np.max(np.abs(x))
    assert v[-1] == pytest.approx(10000.0)


def test_rise_time_must_be_positive():
    with pytest.raises(ValueError, match='rise_time_s'):
        ModifiedReference(0.0)


def test_over_arrays_each_scenario_replans_only_when_its_own_demand_changes():
    """Four scenarios whose demands change at their own times (one mid-transition, one never):
    the (4,) reference gives each exactly what a reference of its own gives for floats."""
    times = np.arange(0, 0.6, 1e-3)
    plans = [lambda t: 30000.0,
             lambda t: 30000.0 if t < 0.1 else 10000.0,              # mid-transition
             lambda t: 0.0 if t < 0.25 else 20000.0,                 # after rest
             lambda t: 5000.0 if t < 0.3 else (25000.0 if t < 0.35 else 15000.0)]
    batch = ModifiedReference(0.2, size=4)
    singles = [ModifiedReference(0.2) for _ in plans]
    for t in times:
        demand = np.array([f(t) for f in plans])
        got = batch.update(t, demand)
        for j, (ref, f) in enumerate(zip(singles, plans)):
            want = ref.update(t, f(t))
            assert (got.value[j], got.rate[j], got.accel[j]) == (want.value, want.rate,
                                                                 want.accel), (t, j)
    np.testing.assert_allclose(batch.sample(0.6).value, [30000.0, 10000.0, 20000.0, 15000.0],
                               rtol=0, atol=1e-6)


def test_a_settled_plan_still_samples_its_past():
    """Once every transition is over the reference keeps its final sample; a query before
    that moment is still the quintic's (the demand player samples at any time)."""
    r = ModifiedReference(0.2)
    r.update(0.0, 30000.0)
    assert r.sample(0.5).value == pytest.approx(30000.0, abs=1e-6)
    mid = r.sample(0.1)
    assert mid.value == pytest.approx(15000.0) and mid.rate == pytest.approx(1.875 * 30000 / 0.2)
    assert r.sample(0.3) is r.sample(0.4)                     # the kept final sample
    r.update(0.5, 10000.0)                                   # a new plan forgets it
    assert r.sample(0.6).value == pytest.approx(20000.0)
