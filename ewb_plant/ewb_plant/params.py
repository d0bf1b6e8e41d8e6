"""Physical parameter set of the EWB corner module (paper section 2.1, DESIGN.md section 3).

One frozen dataclass holds every physical constant in SI units. It is loaded from a YAML file
whose keys are the dataclass field names; loading validates every field and raises
:class:`ParameterError` naming the offending field and value.
"""

from __future__ import annotations

import dataclasses
import math
import re
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = ['EWBParams', 'ParameterError', 'load_params', 'nominal_params', 'NOMINAL_YAML']

#: Default parameter file shipped inside the package (also installed to share/ewb_plant/config).
NOMINAL_YAML = 'ewb_nominal.yaml'


class ParameterError(ValueError):
    """A parameter is missing, unknown, non-numeric, non-finite or physically impossible.

    Attributes
    ----------
    field : str
        Name of the offending field.
    value : object
        The rejected value (``None`` when the field is missing).
    """

    def __init__(self, field: str, value: Any, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field}={value!r}: {reason}')


@dataclasses.dataclass(frozen=True)
class EWBParams:
    """Physical constants of the wedge brake, single-motor model (paper Fig 1, eq 1-11).

    Parameters
    ----------
    wedge_angle_deg : float
        Wedge angle alpha in degrees, 0 < alpha < 45.
    screw_efficiency : float
        Ball-screw efficiency eta of eq 7, 0 < eta <= 1.
    pad_mu_nominal : float
        Design pad friction mu_c, also the Taylor origin mu_0 of eq 56.
    caliper_stiffness_N_m : float
        K_C of eq 5.
    axial_stiffness_N_m : float
        K_A of eq 6.
    axial_damping_N_s_m : float
        D_A of eq 6 (>= 0).
    wedge_mass_kg : float
        m_w of eq 1.
    motor_inertia_kg_m2 : float
        J_M of eq 9.
    motor_torque_constant_N_m_A : float
        k_M of eq 8 and 10 (torque and back-EMF constant).
    motor_resistance_ohm : float
        R_M of eq 8.
    motor_inductance_H : float
        L_M of eq 8.
    motor_damping_N_m_s_rad : float
        d_M of eq 11 (>= 0).
    screw_lead_m : float
        L of eq 6-7: wedge travel per motor revolution.
    supply_voltage_max_V : float
        U_max: the power stage clips the motor voltage to +-U_max.
    max_clamp_force_N : float
        The clamp force no single fault may exceed; demands above it are refused.
    """

    # No defaults: the parameter file (config/ewb_nominal.yaml) is the one source of values.
    wedge_angle_deg: float
    screw_efficiency: float
    pad_mu_nominal: float
    caliper_stiffness_N_m: float
    axial_stiffness_N_m: float
    axial_damping_N_s_m: float
    wedge_mass_kg: float
    motor_inertia_kg_m2: float
    motor_torque_constant_N_m_A: float
    motor_resistance_ohm: float
    motor_inductance_H: float
    motor_damping_N_m_s_rad: float
    screw_lead_m: float
    supply_voltage_max_V: float
    max_clamp_force_N: float

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f.name, value, 'must be a number')
            if not math.isfinite(value):
                raise ParameterError(f.name, value, 'must be finite')
            # Normalise ints from YAML so arithmetic and equality behave as floats.
            object.__setattr__(self, f.name, float(value))
        if not 0.0 < self.wedge_angle_deg < 45.0:
            raise ParameterError('wedge_angle_deg', self.wedge_angle_deg,
                                 'must lie in (0, 45) degrees')
        if not 0.0 < self.screw_efficiency <= 1.0:
            raise ParameterError('screw_efficiency', self.screw_efficiency,
                                 'must lie in (0, 1]')
        for name in ('caliper_stiffness_N_m', 'axial_stiffness_N_m', 'wedge_mass_kg',
                     'motor_inertia_kg_m2', 'motor_torque_constant_N_m_A',
                     'motor_resistance_ohm', 'motor_inductance_H', 'screw_lead_m',
                     'supply_voltage_max_V', 'max_clamp_force_N'):
            if getattr(self, name) <= 0.0:
                raise ParameterError(name, getattr(self, name), 'must be > 0')
        for name in ('axial_damping_N_s_m', 'motor_damping_N_m_s_rad'):
            if getattr(self, name) < 0.0:
                raise ParameterError(name, getattr(self, name), 'must be >= 0')
        check_pad_mu(self, self.pad_mu_nominal, 'pad_mu_nominal')

    @property
    def tan_alpha(self) -> float:
        """tan(alpha), the wedge slope."""
        return math.tan(math.radians(self.wedge_angle_deg))

    def replace(self, **changes: Any) -> 'EWBParams':
        """Return a validated copy with ``changes`` applied."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            name = sorted(unknown)[0]
            raise ParameterError(name, changes[name], 'unknown parameter')
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """All fields as a plain dict (YAML-serialisable)."""
        return dataclasses.asdict(self)


def check_pad_mu(params: EWBParams, mu: float, field: str = 'pad_mu') -> float:
    """Validate a pad friction coefficient against the model's domain.

    The linear model needs mu >= 0 and a positive series stiffness K_D + K_A (eq 35);
    K_D = K_C tan(alpha) (tan(alpha) - mu) of eq 32 becomes very negative for large mu.
    """
    if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not math.isfinite(mu):
        raise ParameterError(field, mu, 'must be a finite number')
    if mu < 0.0:
        raise ParameterError(field, mu, 'must be >= 0')
    k_drive = params.caliper_stiffness_N_m * params.tan_alpha * (params.tan_alpha - mu)
    if k_drive + params.axial_stiffness_N_m <= 0.0:
        raise ParameterError(field, mu, 'gives K_D + K_A <= 0 (eq 35 has no solution)')
    return float(mu)


def params_from_mapping(data: Mapping[str, Any], source: str = '<mapping>') -> EWBParams:
    """Build validated parameters from a mapping with exactly the dataclass field names."""
    if not isinstance(data, Mapping):
        raise ParameterError('<root>', data, f'{source}: expected a mapping of field: value')
    names = [f.name for f in dataclasses.fields(EWBParams)]
    for key in data:
        if key not in names:
            raise ParameterError(str(key), data[key], f'{source}: unknown parameter')
    for name in names:
        if name not in data:
            raise ParameterError(name, None, f'{source}: missing')
    return EWBParams(**{name: _yaml_number(name, data[name]) for name in names})


_FLOAT_LITERAL = re.compile(r'^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$')


def _yaml_number(name: str, value: Any) -> Any:
    # PyYAML follows YAML 1.1, which reads '2.0e7' (no exponent sign) as a string.
    if isinstance(value, str) and _FLOAT_LITERAL.match(value.strip()):
        return float(value)
    return value


def load_params(path: str | Path | None = None) -> EWBParams:
    """Load and validate a parameter YAML file; ``None`` loads the shipped nominal set.

    Raises
    ------
    ParameterError
        A field is missing, unknown, non-numeric, non-finite or out of its physical range.
    OSError
        The file cannot be read.
    """
    if path is None:
        text = resources.files('ewb_plant').joinpath('config', NOMINAL_YAML).read_text()
        source = NOMINAL_YAML
    else:
        text = Path(path).read_text()
        source = str(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError('<file>', source, f'not valid YAML: {exc}') from exc
    return params_from_mapping(data if data is not None else {}, source)


def nominal_params() -> EWBParams:
    """The shipped nominal parameter set (DESIGN.md section 3)."""
    return load_params(None)
