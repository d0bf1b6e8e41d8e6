"""A vehicle stop as one frozen, validated value: what ``ewb-sim vehicle`` runs and a sweep varies.

``vehicle_metrics(spec)`` is the whole of a run: build the car, the road, the corners and the
law from the spec, stop, and return the metrics with the spec beside them. Every field names
the command-line option that sets it; :class:`VehicleSpecError` names that option and the
value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ewb_controller.asmc import SLIDING_LAWS
from ewb_controller.demand_profiles import parse_demand_profile
from ewb_controller.reference import REFERENCES
from ewb_plant.driver import DriverConfig
from ewb_plant.params import EWBParams, ParameterError, check_pad_mu, load_params
from ewb_vehicle.abs import ABS_MODES, AbsLaw, DistributionConfig, make_abs
from ewb_vehicle.corners import Corner, CornerLaw, EwbCorner, IdealCorner
from ewb_vehicle.metrics import stop_metrics
from ewb_vehicle.params import CORNERS, VehicleParams, load_vehicle_params
from ewb_vehicle.road import SIDES, Road
from ewb_vehicle.run import VehicleTrace, simulate_stop
from ewb_vehicle.tyre import BURCKHARDT, MAGIC_FORMULA, TYRE_MODELS
from ewb_vehicle.vehicle import Vehicle

__all__ = ['VehicleSpec', 'VehicleSpecError', 'vehicle_metrics', 'run_vehicle', 'ACTUATORS',
           'CORNER_CONTROLLERS', 'DEFAULT_PAD_MU', 'DEFAULT_SCREW_EFFICIENCY', 'EWB_SLEW_N_S']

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
    ``--params``), rate_hz (``--rate``), max_time_s (``--max-time``).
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

    def __post_init__(self) -> None:
        self._check_choices()
        self._check_numbers()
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
        if self.actuator == 'ideal':
            return [IdealCorner(mu) for mu in self.pad_mu]
        ewb = self.ewb()
        law = CornerLaw(self.controller, self.reference, self.sliding_law)
        return [EwbCorner(ewb, mu, eta, law, self.period_s)
                for mu, eta in zip(self.pad_mu, self.screw_efficiency)]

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
        return out


def run_vehicle(spec: VehicleSpec) -> VehicleTrace:
    """Simulate the stop ``spec`` describes."""
    params = spec.vehicle()
    vehicle = Vehicle(params, spec.road(), spec.speed_m_s, spec.tyre, spec.speed_term_s_m)
    return simulate_stop(vehicle, spec.corners(), spec.law(params), spec.pedal,
                         spec.period_s, spec.max_time_s)


def vehicle_metrics(spec: VehicleSpec) -> dict[str, Any]:
    """The metrics of the stop ``spec`` describes, with the spec under ``'spec'``."""
    return {**stop_metrics(run_vehicle(spec)), 'spec': spec.as_dict()}
