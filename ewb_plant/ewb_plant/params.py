"""Physical parameter set of the EWB corner module (paper section 2.1, docs/design.md section 3).

One frozen dataclass holds every physical constant in SI units. It is loaded from a YAML file
whose keys are the dataclass field names; loading validates every field and raises
:class:`ParameterError` naming the offending field and value.

The physical constants are required keys. The actuator effects beyond the paper (the
encoder, pad contact, progressive caliper stiffness, power stage, measurement delay; see
:mod:`ewb_plant.actuator`) are optional keys of the same file, listed in :data:`EFFECT_KEYS`;
each defaults to off, and with every one off the plant is the paper's.
"""

from __future__ import annotations

import dataclasses
import math
import re
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = ['EWBParams', 'ParameterError', 'load_params', 'nominal_params', 'NOMINAL_YAML',
           'EFFECT_KEYS', 'PHYSICAL_KEYS']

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


_EFFECT_KIND: dict[str, type] = {}
_EFFECT_DEFAULT: dict[str, Any] = {}


def _effect(default: Any, doc: str, kind: type = float) -> Any:
    return dataclasses.field(default=default, metadata={'doc': doc, 'effect': True,
                                                       'kind': kind})


def _table(name: str, value: Any) -> tuple[tuple[float, float], ...]:
    """A list of [x, y] rows of finite numbers, as a tuple of float pairs."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ParameterError(name, value, 'must be a list of [x, y] rows')
    rows = []
    for row in value:
        if (isinstance(row, (str, bytes)) or not isinstance(row, (list, tuple))
                or len(row) != 2):
            raise ParameterError(name, value, f'row {row!r} is not a pair [x, y]')
        pair = tuple(_yaml_number(name, v) for v in row)
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
               for v in pair):
            raise ParameterError(name, value, f'row {list(row)!r}: values must be finite '
                                 'numbers')
        rows.append((float(pair[0]), float(pair[1])))
    return tuple(rows)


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

    The effect fields (optional in the file, all off by default) are documented in
    :mod:`ewb_plant.actuator`; each field's ``metadata['doc']`` says what it does.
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
    # Actuator effects: optional keys, each off at its default (the paper's plant).
    encoder_counts_per_rev: int = _effect(
        0, 'Encoder counts per motor revolution; 0 is the ideal encoder (exact angle and rate).',
        int)
    encoder_rate_filter_hz: float = _effect(
        0.0, "First-order low-pass on the encoder's differenced rate, Hz; 0: no filter.")
    encoder_noise_rad: float = _effect(
        0.0, 'Standard deviation of Gaussian noise on the encoder angle, rad; 0: none.')
    encoder_noise_seed: int = _effect(0, 'Seed of the encoder noise (numpy PCG64).', int)
    measurement_delay_periods: int = _effect(
        0, 'The encoder reading published at t_k is the one sampled at t_(k-d), periods.', int)
    pad_contact: bool = _effect(
        False, 'The pads push only: F_N = max(0, K_C (x_w tan(alpha) - pad_gap_m)).', bool)
    pad_gap_m: float = _effect(
        0.0, 'Pad clearance normal to the disc (needs pad_contact), m.')
    caliper_stiffness_table: tuple[tuple[float, float], ...] = _effect(
        (), 'Progressive caliper: [[F_N, K_C], ...] tangent stiffness (N/m) against clamp force '
        '(N), linear between rows, held after the last; the first row at F_N = 0. Empty: '
        'the constant caliper_stiffness_N_m.', tuple)
    motor_current_limit_A: float = _effect(
        0.0, 'The drive keeps |motor current| at or below this, A; 0: no limit.')
    supply_emf_V: float = _effect(
        0.0, 'Supply EMF, V; 0: the ideal supply of the paper (the stage clips at '
        'supply_voltage_max_V).')
    supply_resistance_ohm: float = _effect(
        0.0, 'Internal resistance of the supply (battery and wiring), ohm.')
    supply_emf_profile: tuple[tuple[float, float], ...] = _effect(
        (), 'Supply sag: [[t_s, emf_V], ...], linear between rows, held at the ends; replaces '
        'supply_emf_V (e.g. [[0, 12], [0.2, 12], [0.25, 9], [0.6, 9], [0.7, 12]] for '
        'cranking).', tuple)
    plant_substeps: int = _effect(
        8, 'Exact sub-steps per control period when contact, stiffness table, current limit '
        "or supply resistance is on (the drive's current loop and the nonlinear forces act "
        'at each).', int)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name in EFFECT_KEYS:
                continue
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
        self._check_effects()

    def _check_effects(self) -> None:
        for name in EFFECT_KEYS:
            kind = _EFFECT_KIND[name]
            value = getattr(self, name)
            if kind is bool:
                if not isinstance(value, bool):
                    raise ParameterError(name, value, 'must be true or false')
            elif kind is int:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                        math.isfinite(value) and value == int(value)):
                    raise ParameterError(name, value, 'must be a whole number')
                if value < 0:
                    raise ParameterError(name, value, 'must be >= 0')
                object.__setattr__(self, name, int(value))
            elif kind is tuple:
                object.__setattr__(self, name, _table(name, value))
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ParameterError(name, value, 'must be a number')
                if not math.isfinite(value):
                    raise ParameterError(name, value, 'must be finite')
                if value < 0:
                    raise ParameterError(name, value, 'must be >= 0')
                object.__setattr__(self, name, float(value))
        if self.pad_gap_m > 0 and not self.pad_contact:
            raise ParameterError('pad_gap_m', self.pad_gap_m, 'needs pad_contact: true (a '
                                 'clearance only exists where the pads can lift off)')
        if self.plant_substeps < 1:
            raise ParameterError('plant_substeps', self.plant_substeps, 'must be >= 1')
        table = self.caliper_stiffness_table
        if table:
            if table[0][0] != 0.0:
                raise ParameterError('caliper_stiffness_table', [list(r) for r in table],
                                     'the first row must be at F_N = 0')
            if any(b[0] <= a[0] for a, b in zip(table, table[1:])):
                raise ParameterError('caliper_stiffness_table', [list(r) for r in table],
                                     'F_N must increase from row to row')
            if any(k <= 0 for _, k in table):
                raise ParameterError('caliper_stiffness_table', [list(r) for r in table],
                                     'every K_C must be > 0')
        prof = self.supply_emf_profile
        if prof:
            if any(b[0] <= a[0] for a, b in zip(prof, prof[1:])):
                raise ParameterError('supply_emf_profile', [list(r) for r in prof],
                                     't_s must increase from row to row')
            if any(v <= 0 for _, v in prof):
                raise ParameterError('supply_emf_profile', [list(r) for r in prof],
                                     'every emf_V must be > 0')

    @property
    def effects_on(self) -> tuple[str, ...]:
        """Names of the effect keys away from their (off) default."""
        return tuple(name for name in EFFECT_KEYS
                     if name not in ('plant_substeps', 'encoder_noise_seed')
                     and getattr(self, name) != _EFFECT_DEFAULT[name])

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

    def as_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (YAML-serialisable: tables as lists of lists)."""
        out = dataclasses.asdict(self)
        for name in EFFECT_KEYS:
            if _EFFECT_KIND[name] is tuple:
                out[name] = [list(row) for row in out[name]]
        return out


#: Optional keys of the parameter file: the actuator effects, all off by default.
EFFECT_KEYS = tuple(f.name for f in dataclasses.fields(EWBParams) if f.metadata.get('effect'))
#: Required keys of the parameter file: the physical constants of the paper's model.
PHYSICAL_KEYS = tuple(f.name for f in dataclasses.fields(EWBParams)
                      if not f.metadata.get('effect'))
_EFFECT_KIND.update({f.name: f.metadata['kind'] for f in dataclasses.fields(EWBParams)
                     if f.metadata.get('effect')})
_EFFECT_DEFAULT.update({f.name: f.default for f in dataclasses.fields(EWBParams)
                        if f.metadata.get('effect')})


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
    for name in PHYSICAL_KEYS:
        if name not in data:
            raise ParameterError(name, None, f'{source}: missing')
    return EWBParams(**{name: _yaml_number(name, data[name]) for name in names
                        if name in data})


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
        source = str(path)
        try:
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise ParameterError('<file>', source, f'cannot read: {exc.strerror or exc}') \
                from None
        try:
            text = raw.decode('utf-8')
        except UnicodeDecodeError:
            raise ParameterError('<file>', source, 'not a text (UTF-8) file') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' at line {where.line + 1}' if where is not None else ''
        raise ParameterError('<file>', source, f'not valid YAML{line}') from None
    return params_from_mapping(data if data is not None else {}, source)


def nominal_params() -> EWBParams:
    """The shipped nominal parameter set (docs/design.md section 3)."""
    return load_params(None)
