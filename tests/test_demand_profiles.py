"""Demand profiles of the demand player (offline): values, holds, and refused specs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ewb_controller.demand_profiles import parse_demand_profile


def test_step_modified_and_sine_profiles():
    step = parse_demand_profile('step:20000,0.1')
    assert [step(t) for t in (0.0, 0.0999, 0.1, 5.0)] == [0.0, 0.0, 20000.0, 20000.0]
    mod = parse_demand_profile('modified:30000,0.2')
    values = np.array([mod(t) for t in np.linspace(0.0, 0.3, 301)])
    assert values[0] == 0.0 and values[-1] == pytest.approx(30000.0, abs=1e-9)
    assert np.all(np.diff(values) >= -1e-9)                       # no overshoot on the way
    assert mod(0.1) == pytest.approx(15000.0, rel=1e-9)            # symmetric quintic
    sine = parse_demand_profile('sine:10000,2000,0.5')
    assert sine(0.5) == pytest.approx(10000.0 + 2000.0 * math.sin(math.pi / 2))


def test_csv_profile_interpolates_and_holds_its_ends(tmp_path):
    path = tmp_path / 'demand.csv'
    path.write_text('t,clamp_force_N\n0.1,0\n0.3,10000\n0.5,4000\n')
    f = parse_demand_profile(f'csv:{path}')
    assert f(0.0) == 0.0 and f(0.2) == pytest.approx(5000.0) and f(0.4) == pytest.approx(7000.0)
    assert f(0.5) == 4000.0 and f(9.0) == 4000.0


@pytest.mark.parametrize('text, named', [
    ('t,clamp_force_N\n0,0\n0.1,nan\n', 'line 3'),
    ('t,clamp_force_N\n0,0\n0.1,-5\n', '-5 N'),
    ('t,clamp_force_N\n0,0\n0,5\n', 'strictly increasing'),
    ('t,force\n0,0\n', "'clamp_force_N'"),
    ('t,clamp_force_N\n', 'no rows'),
])
def test_bad_csv_is_refused_naming_the_problem(tmp_path, text, named):
    path = tmp_path / 'demand.csv'
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        parse_demand_profile(f'csv:{path}')
    assert named in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize('spec, named', [
    ('step:-100', '-100 N'), ('sine:1000,2000,1', '-1000 N'), ('step:inf', 'finite'),
    ('ramp:5', 'expected step'), ('csv:/nonexistent/demand.csv', 'No such file'),
    ('step:1,2,3', 'expected step'),
])
def test_bad_specs_are_refused_naming_the_spec(spec, named):
    with pytest.raises(ValueError) as err:
        parse_demand_profile(spec)
    assert named in str(err.value) and spec in str(err.value)
