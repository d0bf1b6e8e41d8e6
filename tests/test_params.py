"""Parameter file loading and validation (every bad field is named with its value)."""

from __future__ import annotations

import math

import pytest
import yaml

from ewb_plant.model import reduced_coefficients
from ewb_plant.params import EWBParams, ParameterError, load_params


def test_nominal_set_gives_the_design_magnitudes(params):
    assert params.wedge_angle_deg == 20.0 and params.screw_efficiency == 0.65
    c = {mu: reduced_coefficients(params, mu) for mu in (0.2, 0.35, 0.4, 0.6)}
    assert c[0.35].p == pytest.approx(100.5)
    assert c[0.35].r == pytest.approx(5000.0)
    # docs/design.md section 3: q ~ +368, +31.7, -82, -545 1/s^2.
    assert [round(c[mu].q) for mu in (0.2, 0.35, 0.4, 0.6)] == [368, 32, -82, -545]


def _write(tmp_path, data) -> str:
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return str(path)


def test_round_trip_of_the_nominal_file(tmp_path, params):
    assert load_params(_write(tmp_path, params.as_dict())) == params


def test_yaml11_exponent_without_sign_is_read_as_a_number(tmp_path, params):
    text = yaml.safe_dump(params.as_dict()).replace('20000000.0', '2.0e7')
    assert load_params(_write(tmp_path, text)).caliper_stiffness_N_m == 2.0e7


@pytest.mark.parametrize('field, value, reason', [
    ('axial_stiffness_N_m', -1.0e8, '> 0'),
    ('motor_inertia_kg_m2', 0.0, '> 0'),
    ('axial_damping_N_s_m', -5.0, '>= 0'),
    ('wedge_angle_deg', 0.0, '(0, 45)'),
    ('wedge_angle_deg', 45.0, '(0, 45)'),
    ('wedge_angle_deg', 60.0, '(0, 45)'),
    ('screw_efficiency', 0.0, '(0, 1]'),
    ('screw_efficiency', 1.2, '(0, 1]'),
    ('pad_mu_nominal', -0.1, '>= 0'),
    ('pad_mu_nominal', 20.0, 'K_D + K_A'),
    ('motor_resistance_ohm', 'abc', 'number'),
    ('supply_voltage_max_V', True, 'number'),
    ('screw_lead_m', float('nan'), 'finite'),
    ('caliper_stiffness_N_m', float('inf'), 'finite'),
])
def test_bad_field_is_refused_with_its_name_and_value(tmp_path, params, field, value, reason):
    data = params.as_dict()
    data[field] = value
    with pytest.raises(ParameterError) as info:
        load_params(_write(tmp_path, data))
    assert info.value.field == field
    assert field in str(info.value) and reason in str(info.value)
    if isinstance(value, float) and math.isnan(value):
        assert 'nan' in str(info.value)
    else:
        assert repr(value) in str(info.value) or str(value) in str(info.value)


def test_missing_and_unknown_fields_are_named(tmp_path, params):
    data = params.as_dict()
    del data['motor_inductance_H']
    with pytest.raises(ParameterError, match='motor_inductance_H.*missing'):
        load_params(_write(tmp_path, data))
    data = params.as_dict()
    data['wedge_anlge_deg'] = 20.0
    with pytest.raises(ParameterError, match='wedge_anlge_deg.*unknown'):
        load_params(_write(tmp_path, data))


def test_not_a_mapping_and_not_yaml(tmp_path):
    with pytest.raises(ParameterError, match='mapping'):
        load_params(_write(tmp_path, '- 1\n- 2\n'))
    with pytest.raises(ParameterError, match='YAML'):
        load_params(_write(tmp_path, 'a: [1, 2\n'))


def test_replace_validates_and_leaves_the_original(params):
    with pytest.raises(ParameterError, match='screw_efficiency'):
        params.replace(screw_efficiency=0.0)
    with pytest.raises(ParameterError, match='unknown'):
        params.replace(no_such_field=1.0)
    assert params.screw_efficiency == 0.65
    assert params.replace(screw_efficiency=0.7).screw_efficiency == 0.7
    # One source of values: the dataclass has no defaults of its own, the file has them all.
    with pytest.raises(TypeError):
        EWBParams()  # type: ignore[call-arg]
    assert EWBParams(**params.as_dict()) == params
