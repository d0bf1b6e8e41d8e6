"""``ewb-sim``: run one scenario offline, or reproduce the paper's tables and figures.

Exit codes: 0 success, 2 invalid option or parameter file (nothing is written), 1 other error.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ewb_sim.spec import (SpecError, add_run_arguments, out_dir_ok, run_spec,
                                     spec_from_args)

__all__ = ['main', 'build_parser']

_METRICS_HELP = """metrics.json (SI units):
  settling_time_s       last time the clamp force is outside +-2 % of the final demand
                        (null if still outside at the end)
  overshoot_pct         peak above the final demand, % of it
  steady_state_error_N  mean clamp force minus demand over the last 5 % of the run
  max_abs_voltage_V     largest |u| applied (after the +-U_max power stage)
  input_energy_J        integral of u*i dt (exact under the zero-order hold)
  mu_true_final, mu_hat_final, mu_error_final (mu_hat - mu_p at the end)
  mu_rms_error          RMS of mu_hat - mu_p after t = 0.5 s
  diverged              |F_N| exceeded 3x the demand or the state became non-finite
  settling_bound_s      12 V time-optimal settling of the step (exact ZOH model, LP; see
                        ewb-sim bound), null unless a step at t=0 with a constant mu_p
  settling_to_bound     settling_time_s / settling_bound_s
  over the second half of the run:
  tracking_rms_error_N, tracking_peak_error_N   RMS and largest |F_N - demand|
  mu_max_abs_error      largest |mu_hat - mu_p|
  demand_frequency_hz, amplitude_ratio, phase_lag_deg   for a periodic demand: its
                        fundamental, |F_N|/|demand| and the lag of F_N (deg) at it
trace.csv columns: t,demand_N,clamp_force_N,voltage_V,motor_angle_rad,motor_rate_rad_s,
  current_A,mu_true,mu_hat  (voltage_V is applied over [t, t + 1/rate))
"""


def version_of(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return f'%(prog)s {version(package)}'
    except PackageNotFoundError:
        return '%(prog)s (not installed)'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ewb-sim', description='Offline simulation of the electronic wedge brake with the '
        "paper's controllers (no ROS).",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--version', action='version', version=version_of('ewb_sim'))
    sub = parser.add_subparsers(dest='command', required=True,
                                metavar='{run,reproduce,bound,bode,sweep,vehicle}')
    run = sub.add_parser('run', help='simulate one scenario; writes metrics.json, trace.csv, '
                         'plot.png', epilog=_METRICS_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(run)
    run.add_argument('--voltage-profile', default=None, metavar='FILE.csv',
                     help='open loop: drive the plant with this voltage (columns t,voltage_V, '
                     'each value held until the next row); no controller')
    run.add_argument('--out', required=True, metavar='DIR', help='output directory')
    run.add_argument('--no-plot', action='store_true', help='skip plot.png')
    rep = sub.add_parser('reproduce', help="run the paper's scenarios; writes report.md, "
                         'results.json and the figures')
    rep.add_argument('--out', required=True, metavar='DIR', help='output directory')
    rep.add_argument('--json', action='store_true', help='also print the numbers as JSON')
    from ewb_sim.bode import add_bode_parser
    from ewb_sim.bound import add_bound_parser
    add_bound_parser(sub)
    add_bode_parser(sub)
    swp = sub.add_parser('sweep', help='robustness campaign: many scenarios batched on Dask; '
                         'writes results.parquet, summary.json, map_*.png (resumes)')
    swp.add_argument('--spec', required=True, metavar='SPEC.yaml',
                     help='sweep spec: scenarios, seed, base, vary, criteria (README)')
    swp.add_argument('--out', required=True, metavar='DIR', help='output directory')
    swp.add_argument('--scheduler', default=None, metavar='tcp://HOST:8786',
                     help='a running Dask scheduler [an embedded LocalCluster]')
    swp.add_argument('--workers', type=int, default=None, metavar='N',
                     help='workers of the embedded LocalCluster [one per core]')
    from ewb_sim.vehicle_cli import add_vehicle_parser
    add_vehicle_parser(sub)
    return parser


def _print_metrics(metrics: dict) -> None:
    width = max(len(k) for k in metrics)
    for key, value in metrics.items():
        if isinstance(value, float):
            value = f'{value:.6g}'
        print(f'  {key:<{width}}  {value}')


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == 'vehicle':
        from ewb_sim.vehicle_cli import main_vehicle
        return main_vehicle(args, parser.prog)
    if args.command == 'bound':
        from ewb_sim.bound import main_bound
        try:
            return main_bound(args)
        except ValueError as exc:
            SpecError(str(exc)).exit(parser.prog)
    try:
        out = out_dir_ok(args.out)
        if args.command == 'bode':
            from ewb_sim.bode import main_bode
            return main_bode(args, out)
        if args.command == 'sweep':
            from ewb_sim.sweep import main_sweep
            return main_sweep(args)
        if args.command == 'reproduce':
            out.mkdir(parents=True, exist_ok=True)
            from ewb_sim.reproduce import main_reproduce
            return main_reproduce(out, args.json)
        spec = spec_from_args(args)
    except SpecError as exc:
        exc.exit(parser.prog)     # exit code 2, before anything is written
    from ewb_sim.io import write_metrics_json, write_trace_csv
    from ewb_sim.metrics import compute_metrics
    from ewb_sim.bound import bound_for_spec
    trace = run_spec(spec)
    metrics = compute_metrics(trace, bound_for_spec(spec))
    out.mkdir(parents=True, exist_ok=True)
    write_metrics_json(out / 'metrics.json', metrics)
    write_trace_csv(out / 'trace.csv', trace)
    print(f'ewb-sim run: controller={spec.controller} reference={spec.reference} '
          f'demand={spec.demand_profile} mu={spec.mu_profile} eta={spec.eta:g}'
          + (f' sliding_law={spec.sliding_law}' if spec.sliding_law != 'paper' else ''))
    _print_metrics(metrics)
    print(f'metrics: {out / "metrics.json"}')
    if not args.no_plot:
        from ewb_sim.plots import plot_run
        plot_run(trace, out / 'plot.png', f'{spec.controller}, mu_p = {spec.mu_profile}')
        print(f'plot: {out / "plot.png"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
