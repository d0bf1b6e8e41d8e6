"""A vehicle stop as one frozen, validated value: what ``ewb-sim vehicle`` runs and a sweep varies.

``vehicle_metrics(spec)`` is the whole of a run: build the car, the road, the corners and the
law from the spec, stop, and return the metrics with the spec beside them. Every field names
the command-line option that sets it; :class:`VehicleSpecError` names that option and the
value.

The options are read in one place, :func:`spec_from_options` (``ewb-sim vehicle``'s parsed
options, ``ewb-bringup --vehicle``'s, and the vehicle and ABS nodes' parameters through
:func:`spec_from_parameters`); :meth:`VehicleSpec.parameters` writes a spec back as those
parameters, which read back to the same spec.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from ewb_controller.asmc import SLIDING_LAWS
from ewb_controller.demand_profiles import parse_demand_profile
from ewb_controller.reference import REFERENCES
from ewb_plant.driver import DriverConfig
from ewb_plant.params import EWBParams, ParameterError, check_pad_mu, load_params
from ewb_runtime.faults import FaultError, for_corner, parse_faults
from ewb_vehicle.abs import ABS_MODES, AbsLaw, DistributionConfig, make_abs
from ewb_vehicle.corners import Corner, CornerLaw, IdealCorner
from ewb_vehicle.metrics import stop_metrics
from ewb_vehicle.params import CORNERS, VehicleParams, load_vehicle_params
from ewb_vehicle.road import SIDES, Road
from ewb_vehicle.run import VehicleTrace, simulate_stop
from ewb_vehicle.supervised import SupervisedCorner, check_vehicle_faults
from ewb_vehicle.tyre import BURCKHARDT, MAGIC_FORMULA, TYRE_MODELS
from ewb_vehicle.vehicle import Vehicle

__all__ = ['VehicleSpec', 'VehicleSpecError', 'vehicle_metrics', 'run_vehicle', 'vehicle_run',
           'ACTUATORS', 'CORNER_CONTROLLERS', 'DEFAULT_PAD_MU', 'DEFAULT_SCREW_EFFICIENCY',
           'EWB_SLEW_N_S', 'OPTIONS', 'spec_from_options', 'spec_from_parameters']

ACTUATORS = ('ewb', 'ideal')
#: The suite's laws a corner can run (the full-model SMC needs ~50 kHz, not a vehicle's ECU).
CORNER_CONTROLLERS = ('asmc', 'smc', 'pi')
#: Pad friction and screw efficiency per corner (fl, fr, rl, rr): the design values 0.35 and
#: 0.65 with a spread of a few per cent, as four pads and screws from one batch have.
DEFAULT_PAD_MU = (0.36, 0.34, 0.37, 0.33)
DEFAULT_SCREW_EFFICIENCY = (0.65, 0.62, 0.68, 0.65)
#: What the anti-lock laws assume of the EWB's slew, N/s (measured: docs/vehicle.md).
EWB_SLEW_N_S = 3.0e5


class VehicleSpecError(ValueError):
    """An option of a vehicle run is invalid; the message names the option and the value."""


def _fail(option: str, value: Any, reason: str) -> VehicleSpecError:
    return VehicleSpecError(f'{option}={value!r}: {reason}')


@dataclasses.dataclass(frozen=True)
class VehicleSpec:
    """One stop. Fields and their options:

    surface (``--surface``), surface_left/surface_right (``--surface-left/-right``),
    surface_changes (``--surface-change [SIDE:]X_M:SURFACE``, as (x_m, surface, side or None)),
    speed_kmh (``--speed-kmh``), abs (``--abs``), pedal (``--pedal``, the front clamp force
    as a demand profile), tyre (``--tyre``), speed_term_s_m (``--speed-term``), actuator
    (``--actuator``), controller, reference, sliding_law (``--controller``, ``--reference``,
    ``--sliding-law``), pad_mu and screw_efficiency per corner (``--mu``, ``--eta``),
    aero_drag and rolling_resistance (``--aero/--no-aero``, ``--rolling/--no-rolling``; None:
    the parameter file's), distribution (``--distribution``), sensor_teeth
    (``--sensor-teeth``; None: the file's), vehicle_params/ewb_params (``--vehicle-params``,
    ``--params``), rate_hz (``--rate``), max_time_s (``--max-time``), faults and fault_seed
    (``--fault``, corner faults of ``ewb_runtime.faults``; ``--fault-seed``).
    """

    surface: str = 'dry_asphalt'
    surface_left: str | None = None
    surface_right: str | None = None
    surface_changes: tuple[tuple[float, str, str | None], ...] = ()
    speed_kmh: float = 100.0
    abs: str = 'rule'
    pedal: str = 'step:30000'
    tyre: str = 'burckhardt'
    speed_term_s_m: float = 0.0
    actuator: str = 'ewb'
    controller: str = 'asmc'
    reference: str = CornerLaw.reference
    sliding_law: str = CornerLaw.sliding_law
    pad_mu: tuple[float, float, float, float] = DEFAULT_PAD_MU
    screw_efficiency: tuple[float, float, float, float] = DEFAULT_SCREW_EFFICIENCY
    aero_drag: bool | None = None
    rolling_resistance: bool | None = None
    distribution: str = 'static'
    sensor_teeth: int | None = None
    vehicle_params: str | None = None
    ewb_params: str | None = None
    rate_hz: float = 1000.0
    max_time_s: float | None = None
    faults: tuple[str, ...] = ()
    fault_seed: int = 0

    def __post_init__(self) -> None:
        self._check_choices()
        self._check_numbers()
        self._check_faults()
        ewb = self.ewb()
        self.vehicle()
        self.road()
        limit = ewb.max_clamp_force_N
        try:
            pedal = parse_demand_profile(self.pedal)
        except ValueError as exc:
            raise _fail('--pedal', self.pedal, str(exc)) from None
        # On the control grid over the first minute (profiles hold their last value after).
        horizon = min(self.max_time_s if self.max_time_s is not None else 60.0, 60.0)
        t = np.arange(0.0, horizon, 1.0 / self.rate_hz)
        values = np.array([pedal(float(x)) for x in t])
        if not values.size or values.max() <= 0.0:
            raise _fail('--pedal', self.pedal, 'never asks for a clamp force > 0')
        if values.max() > limit:
            raise _fail('--pedal', self.pedal, f'reaches {values.max():g} N, above '
                        f'max_clamp_force_N {limit:g} N of the EWB parameter file')
        if self.actuator == 'ewb':
            guard = DriverConfig()
            for i, (mu, eta) in enumerate(zip(self.pad_mu, self.screw_efficiency)):
                try:
                    check_pad_mu(ewb, mu)
                except ParameterError as exc:
                    raise _fail('--mu', f'{CORNERS[i]}={mu}', exc.reason) from None
                if not 0.0 < mu <= guard.guard_pad_mu_max:
                    raise _fail('--mu', f'{CORNERS[i]}={mu}', 'must lie in (0, '
                                f'{guard.guard_pad_mu_max:g}], the range the motor '
                                "driver's over-force guard covers")
                if not guard.guard_screw_efficiency_min <= eta <= 1.0:
                    raise _fail('--eta', f'{CORNERS[i]}={eta}', 'must lie in '
                                f'[{guard.guard_screw_efficiency_min:g}, 1], the range the '
                                "motor driver's over-force guard covers")
        if self.sensor_teeth is not None and not 0 <= self.sensor_teeth <= 1000:
            raise _fail('--sensor-teeth', self.sensor_teeth, 'must lie in [0, 1000]')

    def _check_choices(self) -> None:
        table = BURCKHARDT if self.tyre == 'burckhardt' else MAGIC_FORMULA
        for option, value, choices in (
                ('--abs', self.abs, ABS_MODES), ('--tyre', self.tyre, TYRE_MODELS),
                ('--actuator', self.actuator, ACTUATORS),
                ('--controller', self.controller, CORNER_CONTROLLERS),
                ('--reference', self.reference, REFERENCES),
                ('--sliding-law', self.sliding_law, SLIDING_LAWS),
                ('--distribution', self.distribution, ('static', 'load'))):
            if value not in choices:
                raise _fail(option, value, f'expected one of {", ".join(choices)}')
        named: list[tuple[str, str | None]] = [
            ('--surface', self.surface), ('--surface-left', self.surface_left),
            ('--surface-right', self.surface_right),
            *(('--surface-change', c[1]) for c in self.surface_changes)]
        for option, surface in named:
            if surface is not None and surface not in table:
                raise _fail(option, surface, f'{self.tyre} has coefficients for '
                            f'{", ".join(table)}')
        for x, _, side in self.surface_changes:
            if side is not None and side not in SIDES:
                raise _fail('--surface-change', side, 'the side must be left or right')
            if not math.isfinite(x):
                raise _fail('--surface-change', x, 'the position must be a finite number of m')

    def _check_numbers(self) -> None:
        if not (math.isfinite(self.speed_kmh) and 0.0 < self.speed_kmh <= 300.0):
            raise _fail('--speed-kmh', self.speed_kmh, 'must lie in (0, 300]')
        if not (math.isfinite(self.rate_hz) and 100.0 <= self.rate_hz <= 100000.0):
            raise _fail('--rate', self.rate_hz, 'must lie in [100, 100000] Hz')
        if not (math.isfinite(self.speed_term_s_m) and 0.0 <= self.speed_term_s_m <= 0.2):
            raise _fail('--speed-term', self.speed_term_s_m, 'must lie in [0, 0.2] s/m')
        if self.max_time_s is not None and not (math.isfinite(self.max_time_s)
                                                and self.max_time_s > 0.0):
            raise _fail('--max-time', self.max_time_s, 'must be > 0')
        for option, values in (('--mu', self.pad_mu), ('--eta', self.screw_efficiency)):
            if len(values) != 4:
                raise _fail(option, values, 'needs one value per corner (fl, fr, rl, rr)')
            for c, v in zip(CORNERS, values):
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                    raise _fail(option, f'{c}={v}', 'must be a finite number > 0')
        if any(e > 1.0 for e in self.screw_efficiency):
            bad = next(e for e in self.screw_efficiency if e > 1.0)
            raise _fail('--eta', bad, 'must be <= 1')

    def _check_faults(self) -> None:
        try:
            schedule = parse_faults(list(self.faults))
            check_vehicle_faults(schedule, CORNERS)
        except FaultError as exc:
            raise VehicleSpecError(f'--fault: {exc}') from None
        if schedule and self.actuator != 'ewb':
            raise _fail('--fault', ';'.join(self.faults), 'corner faults need --actuator ewb')
        if not (isinstance(self.fault_seed, int) and 0 <= self.fault_seed < 2**31):
            raise _fail('--fault-seed', self.fault_seed, 'must be a whole number in [0, 2^31)')

    # -- what the spec builds -------------------------------------------------------------------
    def ewb(self) -> EWBParams:
        try:
            return load_params(self.ewb_params)
        except ParameterError as exc:
            raise _fail('--params', self.ewb_params or 'nominal', str(exc)) from None

    def vehicle(self) -> VehicleParams:
        try:
            params = load_vehicle_params(self.vehicle_params)
            changes: dict[str, Any] = {}
            if self.aero_drag is not None:
                changes['aero_drag'] = self.aero_drag
            if self.rolling_resistance is not None:
                changes['rolling_resistance'] = self.rolling_resistance
            if self.sensor_teeth is not None:
                changes['sensor_teeth'] = self.sensor_teeth
            return params.replace(**changes) if changes else params
        except ParameterError as exc:
            raise _fail('--vehicle-params', self.vehicle_params or 'midsize_car.yaml',
                        str(exc)) from None

    def road(self) -> Road:
        road = Road.split(self.surface_left or self.surface, self.surface_right or self.surface)
        for x, surface, side in self.surface_changes:
            try:
                road = road.with_change(x, surface, side)
            except ValueError as exc:
                raise _fail('--surface-change', f'{x:g}:{surface}', str(exc)) from None
        return road

    @property
    def speed_m_s(self) -> float:
        return self.speed_kmh / 3.6

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def corners(self) -> list[Corner]:
        """Four fresh corners: the ideal actuator, or the EWB as the nodes run it (plant and
        controller cores in lockstep, with this spec's corner faults)."""
        if self.actuator == 'ideal':
            return [IdealCorner(mu) for mu in self.pad_mu]
        ewb = self.ewb()
        law = CornerLaw(self.controller, self.reference, self.sliding_law)
        schedule = parse_faults(list(self.faults))
        return [SupervisedCorner(ewb, law.make(ewb, self.period_s), mu, eta, self.period_s,
                                 corner, for_corner(schedule, corner), self.fault_seed)
                for corner, mu, eta in zip(CORNERS, self.pad_mu, self.screw_efficiency)]

    def law(self, vehicle: VehicleParams) -> AbsLaw:
        """The anti-lock law, with its model of the brake: the EWB's slew (or none for the
        ideal actuator) and the EWB parameter file's design pad friction."""
        slew = EWB_SLEW_N_S if self.actuator == 'ewb' else math.inf
        return make_abs(self.abs, vehicle, distribution=DistributionConfig(self.distribution),
                        actuator_slew_N_s=slew, design_pad_mu=self.ewb().pad_mu_nominal)

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out['surface_changes'] = [list(c) for c in self.surface_changes]
        out['pad_mu'] = dict(zip(CORNERS, self.pad_mu))
        out['screw_efficiency'] = dict(zip(CORNERS, self.screw_efficiency))
        out['faults'] = list(self.faults)
        return out

    def make_vehicle(self) -> Vehicle:
        """The car at its initial state on the spec's road."""
        return Vehicle(self.vehicle(), self.road(), self.speed_m_s, self.tyre,
                       self.speed_term_s_m)

    def parameters(self) -> dict[str, str]:
        """The spec as the vehicle and ABS nodes' parameters (:data:`OPTIONS`, as text)."""
        def text(v: Any) -> str:
            return '' if v is None else repr(float(v)) if isinstance(v, float) else str(v)
        per_corner = {name: ','.join(f'{c}={v!r}' for c, v in zip(CORNERS, values))
                      for name, values in (('mu', self.pad_mu), ('eta', self.screw_efficiency))}
        changes = ';'.join(f'{side + ":" if side else ""}{x!r}:{surface}'
                           for x, surface, side in self.surface_changes)
        flags = {name: '' if v is None else 'true' if v else 'false'
                 for name, v in (('aero', self.aero_drag), ('rolling', self.rolling_resistance))}
        return {
            'surface': self.surface, 'surface_left': text(self.surface_left),
            'surface_right': text(self.surface_right), 'surface_change': changes,
            'speed_kmh': text(self.speed_kmh), 'abs': self.abs, 'pedal': self.pedal,
            'distribution': self.distribution, 'tyre': self.tyre,
            'speed_term': text(self.speed_term_s_m), 'actuator': self.actuator,
            'controller': self.controller, 'reference': self.reference,
            'sliding_law': self.sliding_law, **per_corner, **flags,
            'sensor_teeth': text(self.sensor_teeth), 'vehicle_params': text(self.vehicle_params),
            'params': text(self.ewb_params), 'rate': text(self.rate_hz),
            'max_time': text(self.max_time_s), 'fault': ';'.join(self.faults),
            'fault_seed': str(self.fault_seed)}


#: Every option of a stop (``ewb-sim vehicle``'s destinations; the nodes' parameter names).
OPTIONS = ('surface', 'surface_left', 'surface_right', 'surface_change', 'speed_kmh', 'abs',
           'pedal', 'distribution', 'tyre', 'speed_term', 'actuator', 'controller',
           'reference', 'sliding_law', 'mu', 'eta', 'aero', 'rolling', 'sensor_teeth',
           'vehicle_params', 'params', 'rate', 'max_time', 'fault', 'fault_seed')


def _per_corner(option: str, text: str, default: Sequence[float]) -> tuple[float, ...]:
    """``0.35`` (every corner) or ``fl=0.36,rr=0.33`` (the others keep their default)."""
    values = list(default)
    items = [('', text)] if '=' not in text else [
        (c.strip(), v) for c, _, v in (item.partition('=') for item in text.split(','))]
    for corner, value in items:
        if corner and corner not in CORNERS:
            raise VehicleSpecError(f'{option}={text!r}: corner {corner!r} is not one of '
                                   f'{", ".join(CORNERS)}')
        try:
            number = float(value)
        except ValueError:
            raise VehicleSpecError(f'{option}={text!r}: expected a number or '
                                   'fl=X,fr=X,rl=X,rr=X') from None
        if not corner:
            return (number,) * 4
        values[CORNERS.index(corner)] = number
    return tuple(values)


def _number(option: str, value: Any, whole: bool = False) -> Any:
    """An option's number (given as text, so that a bad one is refused in the same single
    line as every other bad option)."""
    if value is None or isinstance(value, (int, float)):
        return value
    try:
        number = float(value)
        if whole and number != int(number):
            raise ValueError
    except (ValueError, OverflowError):
        kind = 'a whole number' if whole else 'a number'
        raise VehicleSpecError(f'{option}={value!r}: expected {kind}') from None
    return int(number) if whole else number


def _surface_change(text: str) -> tuple[float, str, str | None]:
    """``[left:|right:]X_M:SURFACE``."""
    parts = text.split(':')
    side = parts.pop(0) if len(parts) == 3 else None
    if len(parts) != 2:
        raise VehicleSpecError(f'--surface-change={text!r}: expected [left:|right:]X_M:SURFACE')
    try:
        x = float(parts[0])
    except ValueError:
        raise VehicleSpecError(f'--surface-change={text!r}: X_M={parts[0]!r} is not a '
                               'number') from None
    return x, parts[1], side


def spec_from_options(options: Mapping[str, Any]) -> VehicleSpec:
    """The validated spec of the options (:data:`OPTIONS`; one missing or None takes its
    default; ``surface_change`` and ``fault`` are lists of texts)."""
    o = {name: options.get(name) for name in OPTIONS}
    d = VehicleSpec()
    pad_mu = d.pad_mu if o['mu'] is None else _per_corner('--mu', o['mu'], d.pad_mu)
    eta = d.screw_efficiency if o['eta'] is None else \
        _per_corner('--eta', o['eta'], d.screw_efficiency)
    changes = tuple(_surface_change(t) for t in o['surface_change'] or ())
    chosen: dict[str, Any] = {field: o[name] for field, name in (
        ('surface', 'surface'), ('abs', 'abs'), ('pedal', 'pedal'), ('tyre', 'tyre'),
        ('actuator', 'actuator'), ('controller', 'controller'), ('reference', 'reference'),
        ('sliding_law', 'sliding_law'), ('distribution', 'distribution')) if o[name] is not None}
    return VehicleSpec(
        **chosen, surface_left=o['surface_left'], surface_right=o['surface_right'],
        surface_changes=changes,
        speed_kmh=_number('--speed-kmh', _given(o, 'speed_kmh', d.speed_kmh)),
        speed_term_s_m=_number('--speed-term', _given(o, 'speed_term', d.speed_term_s_m)),
        pad_mu=pad_mu, screw_efficiency=eta,  # type: ignore[arg-type]
        aero_drag=o['aero'], rolling_resistance=o['rolling'],
        sensor_teeth=_number('--sensor-teeth', o['sensor_teeth'], whole=True),
        vehicle_params=o['vehicle_params'], ewb_params=o['params'],
        rate_hz=_number('--rate', _given(o, 'rate', d.rate_hz)),
        max_time_s=_number('--max-time', o['max_time']),
        faults=tuple(o['fault'] or ()),
        fault_seed=_number('--fault-seed', _given(o, 'fault_seed', 0), whole=True))


def _given(options: Mapping[str, Any], name: str, default: Any) -> Any:
    value = options.get(name)
    return default if value is None else value


def spec_from_parameters(values: Mapping[str, str]) -> VehicleSpec:
    """The spec of the nodes' text parameters (:meth:`VehicleSpec.parameters`; '' for an
    option's default)."""
    options: dict[str, Any] = {k: (v if v != '' else None) for k, v in values.items()
                               if k in OPTIONS}
    for name in ('surface_change', 'fault'):
        text = options.get(name)
        options[name] = [t for t in text.split(';') if t.strip()] if text else None
    for name in ('aero', 'rolling'):
        text = options.get(name)
        if text is not None and text not in ('true', 'false'):
            raise VehicleSpecError(f'{name}={text!r}: expected true, false or empty (the '
                                   'parameter file)')
        options[name] = None if text is None else text == 'true'
    return spec_from_options(options)


def vehicle_run(spec: VehicleSpec) -> tuple[VehicleTrace, list[Corner]]:
    """Simulate the stop ``spec`` describes: its trace and the corners as they ended."""
    vehicle = spec.make_vehicle()
    corners = spec.corners()
    trace = simulate_stop(vehicle, corners, spec.law(vehicle.params), spec.pedal,
                          spec.period_s, spec.max_time_s)
    return trace, corners


def run_vehicle(spec: VehicleSpec) -> VehicleTrace:
    """Simulate the stop ``spec`` describes."""
    return vehicle_run(spec)[0]


def vehicle_metrics(spec: VehicleSpec) -> dict[str, Any]:
    """The metrics of the stop ``spec`` describes, with the spec under ``'spec'``."""
    return {**stop_metrics(run_vehicle(spec)), 'spec': spec.as_dict()}
