"""The vehicle and ABS nodes' configuration (plain Python): their own settings, and the stop's
options as text parameters (:data:`ewb_vehicle.spec.OPTIONS`, read by
:func:`ewb_vehicle.spec.spec_from_parameters`: the same reading and the same checks as
``ewb-sim vehicle``'s options).
"""

from __future__ import annotations

import dataclasses

__all__ = ['VehicleNodeConfig', 'OPTION_DOCS']


@dataclasses.dataclass(frozen=True)
class VehicleNodeConfig:
    autostart: bool = dataclasses.field(default=True, metadata={
        'doc': "Start once every corner's controller is connected (an encoder reader and a "
               'voltage writer each); otherwise wait for the ~/start service.'})
    linger: bool = dataclasses.field(default=False, metadata={
        'doc': 'Once the car has stopped, stay up (serving late readers) until stopped, '
               'instead of exiting.'})
    clock_period_s: float = dataclasses.field(default=0.005, metadata={
        'doc': 'Lockstep: simulated time is published on /clock every this much of it, s.',
        'range': (0.0, 1.0)})


def _doc(option: str, what: str) -> str:
    return f'{what} (as ewb-sim vehicle --{option.replace("_", "-")}; empty: its default).'


#: Each stop option as a parameter: what it is.
OPTION_DOCS = {
    'surface': _doc('surface', 'Road surface under every wheel'),
    'surface_left': _doc('surface_left', 'Split-mu: the surface under the left wheels'),
    'surface_right': _doc('surface_right', 'Split-mu: the surface under the right wheels'),
    'surface_change': _doc('surface_change', "Changes along the road, '[SIDE:]X_M:SURFACE' "
                           "joined by ';'"),
    'speed_kmh': _doc('speed_kmh', 'Initial speed, km/h'),
    'abs': _doc('abs', 'Anti-lock law: off, rule or slip'),
    'pedal': _doc('pedal', 'The pedal: the front clamp-force demand as a demand profile, N'),
    'distribution': _doc('distribution', 'Front/rear split: static or load'),
    'tyre': _doc('tyre', 'Tyre-road friction model'),
    'speed_term': _doc('speed_term', "The tyre's speed term c4, s/m"),
    'actuator': _doc('actuator', 'The corners: ewb'),
    'controller': _doc('controller', "Each EWB corner's law (the controllers run it)"),
    'reference': _doc('reference', "The corners' reference shaping (the controllers run it)"),
    'sliding_law': _doc('sliding_law', "The corners' sliding law (the controllers run it)"),
    'mu': _doc('mu', "Pad friction mu_p, every corner or 'fl=X,fr=X,rl=X,rr=X'"),
    'eta': _doc('eta', "Screw efficiency eta_p, every corner or 'fl=X,...'"),
    'aero': _doc('aero', 'Aerodynamic drag: true, false'),
    'rolling': _doc('rolling', 'Rolling resistance: true, false'),
    'sensor_teeth': _doc('sensor_teeth', 'Tone-wheel teeth of the wheel-speed sensors'),
    'vehicle_params': _doc('vehicle_params', 'Vehicle parameter file'),
    'params': _doc('params', 'EWB parameter file'),
    'rate': _doc('rate', 'Control rate of the corners and the ABS, Hz'),
    'max_time': _doc('max_time', 'Give up after this long, s'),
    'fault': _doc('fault', "Corner faults joined by ';' (the plants' own ports act here)"),
    'fault_seed': _doc('fault_seed', "Seed of the schedule's random losses"),
}
