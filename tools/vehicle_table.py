"""The results tables of docs/vehicle.md: each row one ``ewb-sim vehicle`` stop.

Usage: .venv/bin/python tools/vehicle_table.py [--quick]

Every row is ``vehicle_metrics(VehicleSpec(...))`` - what ``ewb-sim vehicle`` computes - and
its options are printed beside it, so each figure can be reproduced with that one command.
``--quick`` leaves out the ice stops (each is 42 s of simulated time with four EWB corners).
"""

from __future__ import annotations

import sys
from typing import Any

from ewb_vehicle.spec import VehicleSpec, vehicle_metrics

#: The tyre's own limit: drag and rolling resistance off (the ideal is v0^2 / (2 mu_peak g)).
BARE: dict[str, Any] = {'aero_drag': False, 'rolling_resistance': False}


def _options(spec: VehicleSpec) -> str:
    d = VehicleSpec()
    parts = []
    for name, flag in (('surface', '--surface'), ('surface_left', '--surface-left'),
                       ('surface_right', '--surface-right'), ('abs', '--abs'),
                       ('actuator', '--actuator'), ('controller', '--controller'),
                       ('reference', '--reference'), ('sliding_law', '--sliding-law'),
                       ('sensor_teeth', '--sensor-teeth')):
        value = getattr(spec, name)
        if value != getattr(d, name) or name in ('surface', 'abs'):
            if value is not None:
                parts.append(f'{flag} {value}')
    for x, surface, side in spec.surface_changes:
        parts.append(f'--surface-change {side + ":" if side else ""}{x:g}:{surface}')
    if spec.aero_drag is False:
        parts.append('--no-aero')
    if spec.rolling_resistance is False:
        parts.append('--no-rolling')
    return ' '.join(parts)


def _cell(value: Any, fmt: str) -> str:
    return '-' if value is None else format(value, fmt)


def row(spec: VehicleSpec) -> str:
    m = vehicle_metrics(spec)
    clamp = max(m['max_clamp_force_N'].values()) / 1e3
    return (f'| `{_options(spec)}` | {_cell(m["stopping_distance_m"], ".2f")} | '
            f'{m["ideal_distance_m"]:.2f} | {_cell(m["distance_to_ideal"], ".3f")} | '
            f'{_cell(m["mfdd_to_peak"], ".3f")} | {_cell(m["adhesion_utilisation"], ".3f")} | '
            f'{m["longest_lock_s"] * 1e3:.0f} | {clamp:.1f} |')


HEADER = ('| options (`ewb-sim vehicle ... --out DIR`) | stop, m | ideal, m | stop / ideal | '
          'MFDD / (mu_peak g) | epsilon | longest lock, ms | max clamp, kN |\n'
          '|---|---|---|---|---|---|---|---|')


def tables(quick: bool) -> dict[str, list[VehicleSpec]]:
    asphalt = [VehicleSpec(surface=s, abs=a, **BARE) for s in ('dry_asphalt', 'wet_asphalt')
               for a in ('rule', 'slip')]
    low = [VehicleSpec(surface=s, abs=a, **BARE) for s in ('snow', 'ice')
           for a in ('rule', 'slip') if not (quick and s == 'ice')]
    mixed = [VehicleSpec(surface_left='dry_asphalt', surface_right='ice', abs=a, **BARE)
             for a in ('rule', 'slip')]
    if not quick:
        mixed += [VehicleSpec(surface_changes=((x, 'ice', None),), abs=a, **BARE)
                  for x in (15.0, 30.0) for a in ('rule', 'slip')]
    actuators = [VehicleSpec(abs=a, actuator='ideal', **BARE) for a in ('rule', 'slip')]
    actuators += [VehicleSpec(abs=a, controller=c, reference=r, sliding_law=law, **BARE)
                  for a in ('rule', 'slip')
                  for c, r, law in (('asmc', 'step', 'time-optimal'),
                                    ('asmc', 'step', 'paper'),
                                    ('asmc', 'modified', 'paper'),
                                    ('smc', 'step', 'time-optimal'),
                                    ('pi', 'step', 'time-optimal'))]
    locked = [VehicleSpec(surface=s, abs='off', **BARE) for s in ('dry_asphalt', 'wet_asphalt')]
    sensors = [VehicleSpec(abs=a, sensor_teeth=48, **BARE) for a in ('rule', 'slip')]
    default_car = [VehicleSpec(abs=a) for a in ('rule', 'slip')]
    return {'Asphalt, EWB corners (asmc, step reference, time-optimal law)': asphalt,
            'Snow and ice, EWB corners': low,
            'Split-mu and dry-to-ice, EWB corners': mixed,
            'Without ABS, EWB corners': locked,
            'What the actuator costs: dry asphalt': actuators,
            'Wheel-speed sensors with a 48-tooth tone wheel: dry asphalt': sensors,
            'The default car (drag and rolling resistance on): dry asphalt': default_car}


def main(argv: list[str]) -> int:
    for title, specs in tables('--quick' in argv).items():
        print(f'\n**{title}**\n\n{HEADER}')
        for spec in specs:
            print(row(spec), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
