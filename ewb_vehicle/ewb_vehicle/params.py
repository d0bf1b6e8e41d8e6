"""Parameters of the car around the four corners: one frozen dataclass, one YAML file.

Every field is a required key of the file (``config/midsize_car.yaml`` is the shipped set;
the sources of its values are in ``docs/vehicle.md``). Loading validates each field against
its kind and range and raises :class:`ewb_plant.params.ParameterError` naming the field and
the value.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

from ewb_plant.params import ParameterError

__all__ = ['VehicleParams', 'load_vehicle_params', 'nominal_vehicle_params', 'CORNERS',
           'FRONT', 'LEFT', 'GRAVITY_M_S2', 'VEHICLE_YAML']

#: Corner order of every per-wheel array: front left, front right, rear left, rear right.
CORNERS = ('fl', 'fr', 'rl', 'rr')
#: Per corner: on the front axle, on the left side.
FRONT = (True, True, False, False)
LEFT = (True, False, True, False)
#: Standard gravity, m/s^2.
GRAVITY_M_S2 = 9.80665
#: The shipped parameter set.
VEHICLE_YAML = 'midsize_car.yaml'


def _field(doc: str, low: float = 0.0, high: float = math.inf, kind: type = float,
           low_open: bool = True) -> Any:
    return dataclasses.field(metadata={'doc': doc, 'low': low, 'high': high, 'kind': kind,
                                       'low_open': low_open})


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """A two-axle car in straight-line braking (SI units; each field's ``doc`` says more).

    Parameters
    ----------
    mass_kg : float
        Vehicle mass m (with driver).
    wheelbase_m : float
        Wheelbase L.
    cg_to_front_axle_m : float
        l_f, CG to front axle; the static front axle load is m g (L - l_f) / L.
    cg_height_m : float
        h, CG height above the road: the pitch load transfer is m a h / L.
    track_width_m : float
        Track (both axles); the split-mu yaw moment arm is track / 2.
    wheel_radius_m : float
        R, dynamic rolling radius of each tyre.
    wheel_inertia_front_kg_m2, wheel_inertia_rear_kg_m2 : float
        J of one wheel (tyre, rim, disc, hub) about its axle.
    brake_radius_front_m, brake_radius_rear_m : float
        r_eff, the effective friction radius of the disc brake (pad centre of pressure).
    brake_faces : int
        Pad faces on the disc per caliper: T_brake = n_faces mu_p F_N r_eff.
    drag_coefficient, frontal_area_m2, air_density_kg_m3 : float
        Aerodynamic drag 0.5 rho c_d A v^2.
    rolling_resistance_coefficient : float
        f_r: rolling resistance f_r m g while the car moves.
    aero_drag, rolling_resistance : bool
        Switch the two resistances (off for the locked-wheel closed form).
    slip_speed_floor_m_s : float
        epsilon of the slip's denominator max(v, omega R, epsilon) (docs/vehicle.md).
    standstill_speed_m_s : float
        Below this vehicle speed the car counts as stopped and the run ends.
    wheel_substeps : int
        Semi-implicit wheel and chassis sub-steps per call of ``Vehicle.step``.
    sensor_teeth : int
        Teeth of each wheel-speed sensor's tone wheel; 0 is the exact wheel speed.
    sensor_window_s : float
        Tooth edges over this window make one speed reading.
    sensor_timer_resolution_s : float
        The edge times are quantised to this timer tick; 0: exact.
    """

    mass_kg: float = _field('Vehicle mass with driver, kg.', 0.0, 1.0e5)
    wheelbase_m: float = _field('Wheelbase L, m.', 0.0, 20.0)
    cg_to_front_axle_m: float = _field('CG to front axle l_f, m (0 < l_f < L).', 0.0, 20.0)
    cg_height_m: float = _field('CG height h above the road, m.', 0.0, 5.0, low_open=False)
    track_width_m: float = _field('Track width, m.', 0.0, 5.0)
    wheel_radius_m: float = _field('Dynamic rolling radius R, m.', 0.0, 2.0)
    wheel_inertia_front_kg_m2: float = _field('Front wheel inertia J, kg m^2.', 0.0, 100.0)
    wheel_inertia_rear_kg_m2: float = _field('Rear wheel inertia J, kg m^2.', 0.0, 100.0)
    brake_radius_front_m: float = _field('Front effective brake radius r_eff, m.', 0.0, 1.0)
    brake_radius_rear_m: float = _field('Rear effective brake radius r_eff, m.', 0.0, 1.0)
    brake_faces: int = _field('Pad faces per caliper (a floating caliper: 2).', 1, 4, int,
                              low_open=False)
    drag_coefficient: float = _field('Aerodynamic drag coefficient c_d.', 0.0, 2.0,
                                     low_open=False)
    frontal_area_m2: float = _field('Frontal area A, m^2.', 0.0, 20.0, low_open=False)
    air_density_kg_m3: float = _field('Air density rho, kg/m^3.', 0.0, 2.0, low_open=False)
    rolling_resistance_coefficient: float = _field('Rolling resistance coefficient f_r.',
                                                   0.0, 0.2, low_open=False)
    aero_drag: bool = _field('Aerodynamic drag on.', kind=bool)
    rolling_resistance: bool = _field('Rolling resistance on.', kind=bool)
    slip_speed_floor_m_s: float = _field('Slip denominator floor epsilon, m/s.', 0.0, 10.0)
    standstill_speed_m_s: float = _field('The car counts as stopped below this, m/s.',
                                         0.0, 1.0)
    wheel_substeps: int = _field('Wheel sub-steps per step.', 1, 1000, int, low_open=False)
    sensor_teeth: int = _field('Tone-wheel teeth; 0: exact wheel speed.', 0, 1000, int,
                               low_open=False)
    sensor_window_s: float = _field('Wheel-speed window, s.', 0.0, 1.0)
    sensor_timer_resolution_s: float = _field('Edge-timer tick, s; 0: exact.', 0.0, 0.01,
                                              low_open=False)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            kind = f.metadata['kind']
            if kind is bool:
                if not isinstance(value, bool):
                    raise ParameterError(f.name, value, 'must be true or false')
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ParameterError(f.name, value, 'must be a finite number')
            if kind is int:
                if value != int(value):
                    raise ParameterError(f.name, value, 'must be a whole number')
                value = int(value)
            else:
                value = float(value)
            low, high = f.metadata['low'], f.metadata['high']
            below = value <= low if f.metadata['low_open'] else value < low
            if below or value > high:
                bracket = '(' if f.metadata['low_open'] else '['
                raise ParameterError(f.name, value, f'must lie in {bracket}{low:g}, {high:g}]')
            object.__setattr__(self, f.name, value)
        if self.cg_to_front_axle_m >= self.wheelbase_m:
            raise ParameterError('cg_to_front_axle_m', self.cg_to_front_axle_m,
                                 f'must be below wheelbase_m {self.wheelbase_m:g}')
        if self.cg_height_m * 1.5 >= self.cg_to_front_axle_m:
            # 1.5 g is beyond every tyre curve here: the rear axle must keep some load there.
            limit = self.cg_to_front_axle_m / 1.5
            raise ParameterError('cg_height_m', self.cg_height_m, 'lifts the rear axle below '
                                 f'1.5 g (needs h < l_f / 1.5 = {limit:g})')

    @property
    def cg_to_rear_axle_m(self) -> float:
        """l_r = L - l_f."""
        return self.wheelbase_m - self.cg_to_front_axle_m

    @property
    def static_front_share(self) -> float:
        """Share of the weight on the front axle at rest, l_r / L."""
        return self.cg_to_rear_axle_m / self.wheelbase_m

    def wheel_inertia_kg_m2(self, corner: int) -> float:
        return self.wheel_inertia_front_kg_m2 if FRONT[corner] else \
            self.wheel_inertia_rear_kg_m2

    def brake_radius_m(self, corner: int) -> float:
        return self.brake_radius_front_m if FRONT[corner] else self.brake_radius_rear_m

    def brake_torque_per_force_m(self, corner: int) -> float:
        """T_brake / (mu_p F_N) = n_faces r_eff, m (the brake force acts on each face)."""
        return self.brake_faces * self.brake_radius_m(corner)

    def static_normal_load_N(self, corner: int) -> float:
        axle = self.static_front_share if FRONT[corner] else 1.0 - self.static_front_share
        return 0.5 * axle * self.mass_kg * GRAVITY_M_S2

    def replace(self, **changes: Any) -> 'VehicleParams':
        """A validated copy with ``changes`` applied."""
        names = {f.name for f in dataclasses.fields(self)}
        for name in changes:
            if name not in names:
                raise ParameterError(name, changes[name], 'unknown vehicle parameter')
        return dataclasses.replace(self, **changes)


def _from_mapping(data: Any, source: str) -> VehicleParams:
    if not isinstance(data, Mapping):
        raise ParameterError('<root>', data, f'{source}: expected a mapping of field: value')
    names = [f.name for f in dataclasses.fields(VehicleParams)]
    for key in data:
        if key not in names:
            raise ParameterError(str(key), data[key], f'{source}: unknown vehicle parameter')
    for name in names:
        if name not in data:
            raise ParameterError(name, None, f'{source}: missing')
    values = {}
    for name in names:
        value = data[name]
        if isinstance(value, str):
            try:
                value = float(value)      # YAML 1.1 reads '1.5e3' as a string
            except ValueError:
                pass
        values[name] = value
    return VehicleParams(**values)


def load_vehicle_params(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle parameter file; ``None``: the shipped mid-size car.

    Raises
    ------
    ParameterError
        The file cannot be read, is not YAML, or a field is missing, unknown or out of range.
    """
    if path is None:
        text = resources.files('ewb_vehicle').joinpath('config', VEHICLE_YAML).read_text()
        source = VEHICLE_YAML
    else:
        source = str(path)
        try:
            text = Path(path).read_text(encoding='utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            raise ParameterError('<file>', source, f'cannot read: {exc}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ParameterError('<file>', source, 'not valid YAML') from None
    return _from_mapping({} if data is None else data, source)


def nominal_vehicle_params() -> VehicleParams:
    """The shipped mid-size car (``config/midsize_car.yaml``)."""
    return load_vehicle_params(None)
