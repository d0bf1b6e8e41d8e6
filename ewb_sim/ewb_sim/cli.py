"""``ewb-sim``: run one scenario offline, or reproduce the paper's tables and figures.

Exit codes: 0 success, 2 invalid option or parameter file (nothing is written), 1 other error.

``--out`` (run, bode, reproduce, sweep): a directory that does not exist or is empty is written;
an existing one that is not empty is refused (exit 2, nothing written) unless ``--overwrite``,
which writes into it and then names on stderr the files it replaced and those it left from
before. A sweep's directory is its resume directory: one that holds a sweep (``chunks/``) is
resumed without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from ewb_sim.spec import SpecError, add_run_arguments, out_dir_ok, spec_from_args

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
  current_A,mu_true,mu_hat,clamp_force_hat_N  (voltage_V is applied over [t, t + 1/rate);
  clamp_force_hat_N, the law's F_N-hat (encoder-only for asmc/smc), is absent open loop)
The printed summary groups these, says why a metric does not apply, judges settling <= 0.25 s,
overshoot <= 1 % and |mu error| <= 0.02, and warns in words of what is physically alarming.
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
                                metavar='{run,reproduce,bound,bode,sweep,vehicle,check}')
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
    swp.add_argument('--spec', default=None, metavar='SPEC.yaml',
                     help='sweep spec of a corner: scenarios, seed, base, vary, criteria '
                     '(docs/campaigns.md); or --vehicle')
    swp.add_argument('--out', required=True, metavar='DIR', help='output directory')
    swp.add_argument('--scheduler', default=None, metavar='tcp://HOST:8786',
                     help='a running Dask scheduler [an embedded LocalCluster]')
    swp.add_argument('--workers', type=int, default=None, metavar='N',
                     help='workers of the embedded LocalCluster [one per core]')
    from ewb_sim.vehicle_sweep import add_vehicle_sweep_arguments
    add_vehicle_sweep_arguments(swp)
    for name in ('run', 'reproduce', 'bode', 'sweep'):
        resume = ' (a sweep directory is resumed without it)' if name == 'sweep' else ''
        sub.choices[name].add_argument(
            '--overwrite', action='store_true',
            help=f'write into an existing --out that is not empty{resume}; the files replaced '
            'and those left from before are named on stderr')
    from ewb_sim.vehicle_cli import add_vehicle_parser
    add_vehicle_parser(sub)
    from ewb_sim.check.cli import add_check_arguments
    add_check_arguments(sub.add_parser(
        'check', help="score a law against the paper's scenarios, the 12 V bound, an ABS "
        'pattern, a robustness sweep and controller-side faults (as ewb-check)'))
    return parser


def sub_parser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The parser of the sub-command ``name``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found: argparse.ArgumentParser = sub.choices[name]
    return found


def _entries(out: Path) -> dict[str, tuple[int, int, int]]:
    """Every file under ``out`` (relative path) with what changes when it is rewritten."""
    if not out.is_dir():
        return {}
    found = {}
    for p in sorted(out.rglob('*')):
        if p.is_file():
            st = p.stat()
            found[str(p.relative_to(out))] = (st.st_mtime_ns, st.st_ino, st.st_size)
    return found


def _name_replaced(prog: str, out: Path, before: dict[str, tuple[int, int, int]]) -> None:
    """With --overwrite: which files of the earlier contents this run replaced, which it left."""
    if not before:
        return
    after = _entries(out)
    replaced = [n for n, v in before.items() if n in after and after[n] != v]
    kept = [n for n, v in before.items() if after.get(n) == v]

    def names(ns: list[str]) -> str:
        return ', '.join(ns[:8]) + (f' and {len(ns) - 8} more' if len(ns) > 8 else '')
    print(f'{prog}: --overwrite: in {out}: replaced {names(replaced) or "nothing"}'
          + (f'; left from before: {names(kept)}' if kept else ''), file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if args.command == 'check':
        from ewb_sim.check.cli import run_check
        return run_check(args, f'{parser.prog} check', argv[1:])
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
        out = out_dir_ok(args.out, overwrite=args.overwrite,
                         resume_marker='chunks' if args.command == 'sweep' else None)
        before = _entries(out) if args.overwrite else {}
        if args.command == 'bode':
            from ewb_sim.bode import main_bode
            code = main_bode(args, out)
            _name_replaced(f'{parser.prog} bode', out, before)
            return code
        if args.command == 'sweep':
            from ewb_sim.sweep import main_sweep
            from ewb_sim.vehicle_sweep import check_sweep_mode, main_vehicle_sweep
            check_sweep_mode(args, sub_parser(parser, 'sweep'))
            code = main_vehicle_sweep(args) if args.vehicle else main_sweep(args)
            _name_replaced(f'{parser.prog} sweep', out, before)
            return code
        if args.command == 'reproduce':
            out.mkdir(parents=True, exist_ok=True)
            from ewb_sim.reproduce import main_reproduce
            code = main_reproduce(out, args.json)
            _name_replaced(f'{parser.prog} reproduce', out, before)
            return code
        spec = spec_from_args(args)
    except SpecError as exc:
        exc.exit(parser.prog)     # exit code 2, before anything is written
    from ewb_sim.io import write_metrics_json, write_trace_csv
    from ewb_sim.metrics import compute_metrics
    from ewb_sim.bound import bound_for_spec
    if spec.faults:
        from ewb_sim.faultfig import fault_figures, write_fault_figures
        from ewb_sim.spec import run_corner
        run = run_corner(spec)
        trace = run.trace
        figures = fault_figures(spec.faults, spec.fault_seed, {'': trace}, run.onsets(),
                                run.role_counts(), run.killed())
    else:
        from ewb_sim.trace import run_keeping_estimates
        trace = run_keeping_estimates(spec)
    metrics = compute_metrics(trace, bound_for_spec(spec))
    out.mkdir(parents=True, exist_ok=True)
    write_metrics_json(out / 'metrics.json', metrics)
    write_trace_csv(out / 'trace.csv', trace)
    if spec.faults:
        write_fault_figures(out / 'faults.json', figures)
    from ewb_sim.summary import format_summary, scenario_line
    print(format_summary(metrics, spec, trace))
    print(f'metrics: {out / "metrics.json"}')
    if not args.no_plot:
        from ewb_sim.plots import plot_run
        plot_run(trace, out / 'plot.png', scenario_line(spec), metrics)
        print(f'plot: {out / "plot.png"}')
    _name_replaced(f'{parser.prog} run', out, before)
    return 0


if __name__ == '__main__':
    sys.exit(main())
