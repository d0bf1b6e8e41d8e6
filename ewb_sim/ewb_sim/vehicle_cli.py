"""``ewb-sim vehicle``: one straight-line stop of the car with four EWB corners (no ROS).

Writes ``metrics.json`` (the figures of ``ewb_vehicle.metrics`` and the spec), ``trace.csv``
(one row per control period, SI column names), ``plot.png`` and, with ``--fault``,
``faults.json`` (:func:`vehicle_fault_figures`). A bad option is one line on stderr naming it,
exit code 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ewb_sim.spec import SpecError, out_dir_ok

__all__ = ['add_vehicle_parser', 'add_vehicle_arguments', 'EPILOG', 'main_vehicle',
           'spec_from_vehicle_args', 'trace_columns', 'write_vehicle_outputs',
           'vehicle_fault_figures', 'plot_vehicle']

EPILOG = """metrics.json (SI units; distances and times from the pedal's application):
  stopping_distance_m, stopping_time_s, ideal_distance_m (every tyre at its peak),
  distance_to_ideal, mu_peak, mean_deceleration_m_s2, mfdd_m_s2 (UN R13), mfdd_to_peak,
  adhesion_utilisation (z_AL / k_M), longest_lock_s (wheel not turning while v > 1 m/s),
  slip_rms, max_clamp_force_N (per corner), yaw_moment_peak_N_m,
  yaw_moment_integral_N_m_s, speed_all_locked_m_s, distance_after_all_locked_m
docs/vehicle.md defines each.
"""


def add_vehicle_parser(sub: Any) -> None:
    p = sub.add_parser('vehicle', help='one straight-line stop of the car with four corners; '
                       'writes metrics.json, trace.csv, plot.png', epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_vehicle_arguments(p)
    p.add_argument('--out', required=True, metavar='DIR', help='output directory')
    p.add_argument('--no-plot', action='store_true', help='skip plot.png')


def add_vehicle_arguments(p: Any, skip: tuple[str, ...] = ()) -> None:
    """The options of a stop (``ewb-sim vehicle``'s and ``ewb-bringup --vehicle``'s; read by
    :func:`ewb_vehicle.spec.spec_from_options`) on ``p`` (a parser or an argument group), but
    for those named in ``skip`` (``'--surface'``, ...): a vehicle sweep draws them itself."""

    def add(flag: str, **kwargs: Any) -> None:
        if flag not in skip:
            p.add_argument(flag, **kwargs)
    from ewb_vehicle.abs import ABS_MODES
    from ewb_vehicle.spec import (ACTUATORS, CORNER_CONTROLLERS, DEFAULT_PAD_MU,
                                  DEFAULT_SCREW_EFFICIENCY, VehicleSpec)
    from ewb_vehicle.tyre import SURFACES, TYRE_MODELS
    d = VehicleSpec.__dataclass_fields__
    add('--surface', default=d['surface'].default, metavar='SURFACE',
        help=f'road surface under every wheel: {", ".join(SURFACES)} [%(default)s]')
    add('--surface-left', default=None, metavar='SURFACE',
        help='split-mu: the surface under the left wheels [--surface]')
    add('--surface-right', default=None, metavar='SURFACE',
        help='split-mu: the surface under the right wheels [--surface]')
    add('--surface-change', action='append', default=None,
        metavar='[SIDE:]X_M:SURFACE',
        help='from X_M metres along the road (the front axle starts at 0) the '
        'surface is SURFACE, on one side or both; repeatable')
    add('--speed-kmh', default=d['speed_kmh'].default, metavar='KMH',
        help='initial speed [%(default)s]')
    add('--abs', metavar='{' + ','.join(ABS_MODES) + '}',
        default=d['abs'].default,
        help='anti-lock law: off (the distributed pedal), rule (phase-plane rules), '
        'slip (PD/PI on the estimated slip) [%(default)s]')
    add('--pedal', default=d['pedal'].default, metavar='SPEC',
        help='the pedal: the FRONT clamp-force demand in N as a demand profile '
        '(step:F[,T_S], modified:F[,RISE_S], ...; the rear gets its share) '
        '[%(default)s]')
    add('--distribution', metavar='{static,load}',
        default=d['distribution'].default,
        help='front/rear split: static (ideal at 0.8 g) or load (ideal at the '
        'estimated deceleration) [%(default)s]')
    add('--tyre', metavar='{' + ','.join(TYRE_MODELS) + '}',
        default=d['tyre'].default,
        help='tyre-road friction model [%(default)s]')
    add('--speed-term', default=d['speed_term_s_m'].default,
        metavar='C4', help="the tyre's speed term exp(-c4 v), s/m; 0 off "
        '(published 0.02-0.04) [%(default)s]')
    add('--actuator', metavar='{' + ','.join(ACTUATORS) + '}',
        default=d['actuator'].default,
        help='the corners: the EWB with its controller, or the ideal actuator '
        '(clamp force = demand) [%(default)s]')
    add('--controller', metavar='{' + ','.join(CORNER_CONTROLLERS) + '}',
        default=d['controller'].default,
        help="each EWB corner's law: adaptive SMC, fixed SMC, PI baseline "
        '[%(default)s]')
    add('--reference', metavar='{step,modified}', default=d['reference'].default,
        help='asmc/smc reference shaping (modified re-plans 0.2 s at every demand '
        'change: too slow for ABS) [%(default)s]')
    add('--sliding-law', metavar='{paper,time-optimal}',
        default=d['sliding_law'].default,
        help='asmc/smc sliding law [%(default)s]')
    add('--mu', default=None, metavar='X|fl=X,...',
        help='pad friction mu_p, every corner or per corner '
        f'[{",".join(map(str, DEFAULT_PAD_MU))}]')
    add('--eta', default=None, metavar='X|fl=X,...',
        help='screw efficiency eta_p, every corner or per corner '
        f'[{",".join(map(str, DEFAULT_SCREW_EFFICIENCY))}]')
    add('--aero', action=argparse.BooleanOptionalAction, default=None,
        help='aerodynamic drag [the vehicle parameter file: on]')
    add('--rolling', action=argparse.BooleanOptionalAction, default=None,
        help='rolling resistance [the vehicle parameter file: on]')
    add('--sensor-teeth', default=None, metavar='N',
        help='tone-wheel teeth of the wheel-speed sensors; 0 exact [file: 0]')
    add('--vehicle-params', default=None, metavar='FILE.yaml',
        help='vehicle parameter file [ewb_vehicle/config/midsize_car.yaml]')
    add('--params', default=None, metavar='FILE.yaml',
        help='EWB parameter file [the nominal set]')
    add('--rate', default=d['rate_hz'].default, metavar='HZ',
        help='control rate of the corners and the ABS [%(default)s]')
    add('--max-time', default=None, metavar='S',
        help='give up after this long [twice the locked stop on the slipperiest '
        'surface + 2 s]')
    add('--fault', action='append', default=None, metavar='SPEC',
        help='a corner fault, [CORNER/]KIND[:ARG...]@T[+D] (no corner: every '
        'corner): kill:controller, stop:controller (+D), lie:controller:V, '
        'nan-encoder, loss:encoder|command:P%%, bad-stamp:encoder:S, drop:command; '
        'repeatable, with the semantics of a lockstep ROS run; writes faults.json')
    add('--fault-seed', default=d['fault_seed'].default, metavar='N',
        help="seed of the schedule's random losses [%(default)s]")


def spec_from_vehicle_args(args: argparse.Namespace) -> Any:
    """The validated :class:`ewb_vehicle.spec.VehicleSpec` of the options."""
    from ewb_vehicle.spec import VehicleSpecError, spec_from_options
    try:
        return spec_from_options(vars(args))
    except VehicleSpecError as exc:
        raise SpecError(str(exc)) from None


def trace_columns(trace: Any) -> tuple[list[str], list[np.ndarray]]:
    """trace.csv's header and columns (SI names; per corner fl, fr, rl, rr)."""
    from ewb_vehicle.params import CORNERS
    from ewb_vehicle.run import PHASES
    names = ['t_s', 'pedal_N', 'vehicle_speed_m_s', 'travel_m', 'deceleration_m_s2',
             'vehicle_speed_hat_m_s']
    cols = [trace.t_s, trace.pedal_N, trace.speed_m_s, trace.travel_m,
            trace.deceleration_m_s2, trace.speed_hat_m_s]
    for field, name in (('wheel_speed_rad_s', 'wheel_speed_{}_rad_s'),
                        ('wheel_speed_measured_rad_s', 'wheel_speed_measured_{}_rad_s'),
                        ('slip', 'slip_{}'), ('slip_hat', 'slip_hat_{}'),
                        ('demand_N', 'demand_{}_N'), ('clamp_force_N', 'clamp_force_{}_N'),
                        ('brake_torque_Nm', 'brake_torque_{}_N_m'),
                        ('tyre_force_N', 'tyre_force_{}_N'),
                        ('normal_load_N', 'normal_load_{}_N'), ('voltage_V', 'voltage_{}_V')):
        data = getattr(trace, field)
        for i, c in enumerate(CORNERS):
            names.append(name.format(c))
            cols.append(data[:, i])
    for i, c in enumerate(CORNERS):
        names.append(f'abs_phase_{c}')
        cols.append(np.array([PHASES[k].value for k in trace.phase[:, i]]))
    return names, cols


def _write_trace(path: Path, trace: Any) -> None:
    names, cols = trace_columns(trace)
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*cols):
            w.writerow([v if isinstance(v, str) else repr(float(v)) for v in row])


def plot_vehicle(trace: Any, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from ewb_vehicle.params import CORNERS
    t = trace.t_s
    radius = trace.params.wheel_radius_m
    fig = plt.figure(figsize=(11, 10))
    grid = fig.add_gridspec(4, 2)
    ax = fig.add_subplot(grid[0, :])
    ax.plot(t, trace.speed_m_s, 'k', lw=2, label='vehicle')
    ax.plot(t, trace.speed_hat_m_s, 'k--', lw=1, label='ABS reference')
    for i, c in enumerate(CORNERS):
        ax.plot(t, trace.wheel_speed_rad_s[:, i] * radius, lw=1, label=f'wheel {c}')
    ax.set_ylabel('speed, m/s')
    ax.legend(ncol=3, fontsize=8)
    ax.set_title(title)
    ax = fig.add_subplot(grid[1, :], sharex=ax)
    for i, c in enumerate(CORNERS):
        ax.plot(t, trace.slip[:, i], lw=1, label=c)
    ax.set_ylabel('slip')
    ax.legend(ncol=4, fontsize=8)
    for i, c in enumerate(CORNERS):
        ax = fig.add_subplot(grid[2 + i // 2, i % 2], sharex=ax)
        ax.plot(t, trace.demand_N[:, i] / 1e3, lw=1, label='demand')
        ax.plot(t, trace.clamp_force_N[:, i] / 1e3, lw=1, label='clamp force')
        ax.set_ylabel(f'{c}, kN')
        ax.legend(fontsize=8)
        if i >= 2:
            ax.set_xlabel('t, s')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    return value


def vehicle_fault_figures(spec: Any, trace: Any, onsets: dict[str, float],
                          counts: dict[str, dict[str, int]], killed: list[str]) -> dict[str, Any]:
    """faults.json of a vehicle run, alike offline and from a ROS run's statuses: the schedule,
    each corner node's first ERROR (``fl/plant:command``: when the driver released), how long
    after the first fault, the counters of the nodes that lived to the end, the largest clamp
    force per corner, and the stop."""
    from ewb_sim.faultfig import fault_figures
    from ewb_vehicle.metrics import stop_metrics
    from ewb_vehicle.params import CORNERS
    figures = fault_figures(list(spec.faults), spec.fault_seed, {}, onsets, counts, killed)
    figures['max_clamp_force_N'] = {c: float(np.max(trace.clamp_force_N[:, i]))
                                    for i, c in enumerate(CORNERS)}
    m = stop_metrics(trace)
    figures['stop'] = {k: m[k] for k in ('stopping_distance_m', 'stopping_time_s', 'stopped')
                       if k in m}
    return figures


def write_vehicle_outputs(out: Path, spec: Any, trace: Any, plot: bool,
                          prog: str = 'ewb-sim vehicle') -> dict[str, Any]:
    """metrics.json, trace.csv, the summary lines and plot.png of one stop; its metrics."""
    from ewb_vehicle.metrics import stop_metrics
    metrics = {**stop_metrics(trace), 'spec': spec.as_dict()}
    out.mkdir(parents=True, exist_ok=True)
    (out / 'metrics.json').write_text(json.dumps(_json_ready(metrics), indent=2) + '\n')
    _write_trace(out / 'trace.csv', trace)
    road = spec.road().describe()
    print(f'{prog}: {road}, {spec.speed_kmh:g} km/h, abs={spec.abs}, '
          f'actuator={spec.actuator}' + (f' ({spec.controller})' if spec.actuator == 'ewb'
                                         else ''))
    for key in ('stopping_distance_m', 'ideal_distance_m', 'distance_to_ideal', 'mfdd_m_s2',
                'mfdd_to_peak', 'longest_lock_s'):
        value = metrics[key]
        print(f'  {key:<22} {value:.6g}' if isinstance(value, float) else
              f'  {key:<22} {value}')
    print(f'metrics: {out / "metrics.json"}')
    if plot:
        plot_vehicle(trace, out / 'plot.png', f'{road}, abs={spec.abs}, {spec.actuator}')
        print(f'plot: {out / "plot.png"}')
    return metrics


def main_vehicle(args: argparse.Namespace, prog: str) -> int:
    try:
        out = out_dir_ok(args.out)
        spec = spec_from_vehicle_args(args)
    except SpecError as exc:
        exc.exit(prog)          # exit code 2, before anything is written
    from ewb_vehicle.params import CORNERS
    from ewb_vehicle.spec import vehicle_run
    trace, corners = vehicle_run(spec)
    write_vehicle_outputs(out, spec, trace, not args.no_plot)
    if spec.faults:
        onsets = {f'{c}/{k}': v for c, corner in zip(CORNERS, corners)
                  for k, v in corner.onsets().items()}     # type: ignore[attr-defined]
        killed = [f'{c}/controller' for c, corner in zip(CORNERS, corners)
                  if corner.killed]                        # type: ignore[attr-defined]
        counts = {f'{c}/{role}': v for c, corner in zip(CORNERS, corners)
                  for role, v in corner.counts().items()}  # type: ignore[attr-defined]
        from ewb_sim.faultfig import write_fault_figures
        write_fault_figures(out / 'faults.json',
                            vehicle_fault_figures(spec, trace, onsets, counts, killed))
        print(f'faults: {out / "faults.json"}')
    return 0
