"""``ewb-check`` (and ``ewb-sim check``): the conformance report of a brake law.

Exit codes: 0 every criterion passed, 1 one or more failed, 2 bad input (one line naming the
option and its value; nothing written).
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from ewb_sim.spec import SpecError, out_dir_ok

__all__ = ['main', 'add_check_arguments', 'run_check', 'build_parser']

DEFAULT_OUT = 'out/check'
MAX_SCENARIOS = 10000


def add_check_arguments(parser: argparse.ArgumentParser) -> None:
    from ewb_sim.check.battery import QUICK_SCENARIOS, SWEEP_SCENARIOS
    parser.add_argument('--controller', required=True, metavar='SPEC',
                        help='the law: a built-in name (asmc, smc, pi, ...), a plug-in '
                        'package.module:Class or an ewb.controllers entry point, or '
                        'external[:NODE_FQN] (a controller node you start)')
    parser.add_argument('--out', default=DEFAULT_OUT, metavar='DIR',
                        help='report directory: report.md, report.html, report.json, a PNG '
                        'per criterion, sweep/ [%(default)s]')
    parser.add_argument('--overwrite', action='store_true',
                        help='write into an existing --out that is not empty')
    parser.add_argument('--quick', action='store_true',
                        help=f'a sweep of {QUICK_SCENARIOS} scenarios instead of '
                        f'{SWEEP_SCENARIOS} (everything else as the full battery)')
    parser.add_argument('--scenarios', type=int, default=None, metavar='N',
                        help=f'scenarios of the robustness sweep, 1-{MAX_SCENARIOS} '
                        f'[{SWEEP_SCENARIOS}, --quick {QUICK_SCENARIOS}]')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help='Dask workers of the sweep (processes; 0: threads in this '
                        'process, for small sweeps) [one per core]')
    parser.add_argument('--scheduler', default=None, metavar='tcp://HOST:8786',
                        help='run the sweep on a running Dask scheduler instead')
    parser.add_argument('--reference', choices=('step', 'modified'), default='step',
                        help="the built-in SMC's reference shaping (a plug-in ignores it); "
                        'step: the law is scored on the demands as they come [%(default)s]')
    parser.add_argument('--sliding-law', default='paper', metavar='LAW',
                        help="the built-in SMC's sliding law: paper or time-optimal "
                        '[%(default)s]')
    parser.add_argument('--groups', default='', metavar='LIST',
                        help='score only these groups of the battery, comma-separated: '
                        'paper, bound, tracking, sweep, faults [all]')
    parser.add_argument('--no-plots', action='store_true',
                        help='skip the PNGs (the report names no figure)')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ewb-check', description="Score a brake law against the paper's scenarios, the "
        '12 V bound, an ABS pattern, a robustness sweep and controller-side faults; a report '
        'in words with the command that reruns each case (docs/conformance.md).')
    add_check_arguments(parser)
    return parser


def _validated(args: argparse.Namespace) -> tuple[Any, Path, int, tuple[str, ...]]:
    """(law, output directory, sweep scenarios, groups); SpecError naming the first bad
    option."""
    from ewb_sim.check.battery import GROUPS, QUICK_SCENARIOS, SWEEP_SCENARIOS
    from ewb_sim.check.law import Law
    law = Law(args.controller, args.reference, args.sliding_law)
    law.check()
    if law.external:
        from ewb_sim.check.external import check_external
        check_external(law)
    scenarios = args.scenarios
    if scenarios is None:
        scenarios = QUICK_SCENARIOS if args.quick else SWEEP_SCENARIOS
    elif not 1 <= scenarios <= MAX_SCENARIOS:
        raise SpecError(f'--scenarios={scenarios!r}: must lie in [1, {MAX_SCENARIOS}]')
    if args.workers is not None and args.workers < 0:
        raise SpecError(f'--workers={args.workers!r}: must be >= 0 (0: threads in this '
                        'process)')
    if args.workers is not None and args.scheduler:
        raise SpecError(f'--workers={args.workers!r}: a --scheduler brings its own workers')
    groups = tuple(g.strip() for g in args.groups.split(',') if g.strip())
    unknown = [g for g in groups if g not in GROUPS]
    if unknown or (args.groups.strip() and not groups):
        raise SpecError(f'--groups={args.groups!r}: expected a comma-separated list of '
                        f'{", ".join(GROUPS)}')
    return law, out_dir_ok(args.out, overwrite=args.overwrite), scenarios, groups


def _dask_sweep(args: argparse.Namespace) -> Any:
    """The law's sweep through ``ewb-sim sweep``'s machinery: Dask, results in DIR/sweep."""
    def sweep(doc: dict[str, Any], directory: Path) -> list[dict[str, Any]]:
        import pyarrow.parquet as pq
        import yaml
        from ewb_sim.sweep import parse_sweep_spec, run_sweep
        # A rerun with --overwrite computes again: the law may have changed since.
        shutil.rmtree(directory / 'chunks', ignore_errors=True)
        directory.mkdir(parents=True, exist_ok=True)
        (directory / 'spec.yaml').write_text(yaml.safe_dump(doc, sort_keys=False))
        spec = parse_sweep_spec(doc, str(directory / 'spec.yaml'))
        scheduler, close = args.scheduler, None
        if args.workers == 0:
            from distributed import LocalCluster
            cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                   dashboard_address=None)
            scheduler, close = cluster.scheduler_address, cluster.close
        try:
            run_sweep(spec, directory, scheduler=scheduler, workers=args.workers or None,
                      say=lambda msg: print(msg, file=sys.stderr, flush=True),
                      maps=not args.no_plots)
        finally:
            if close is not None:
                close()
        return list(pq.read_table(directory / 'results.parquet').to_pylist())
    return sweep


def run_check(args: argparse.Namespace, prog: str, argv: Sequence[str]) -> int:
    """Validate, score, report; the exit code."""
    try:
        law, out, scenarios, groups = _validated(args)
    except SpecError as exc:
        exc.exit(prog)
    from ewb_sim.check.battery import Context, keep_reference, reference_figures, run_battery
    from ewb_sim.check.external import ExternalRunError
    from ewb_sim.check.law import REFERENCE_LAW
    from ewb_sim.check.report import summary_lines, write_report

    def say(msg: str) -> None:
        print(f'[{prog}] {msg}', file=sys.stderr, flush=True)
    t0 = time.monotonic()
    reference = None
    if law != REFERENCE_LAW:
        say("the suite's asmc on the same battery (the reference column)")
        reference = reference_figures(scenarios, groups)
    out.mkdir(parents=True, exist_ok=True)
    # The runs of a check before this one (--overwrite) are not this check's.
    shutil.rmtree(out / 'external', ignore_errors=True)
    ctx = Context(law, args.out, scenarios, reference, _dask_sweep(args), say, groups=groups)
    try:
        criteria = run_battery(ctx)
    except ExternalRunError as exc:
        print(f'{prog}: the external controller could not be scored: {exc}', file=sys.stderr)
        return 1
    if law == REFERENCE_LAW:
        keep_reference(scenarios, criteria, groups)
    meta = {'command': shlex.join([prog, *argv]), 'quick': bool(args.quick),
            'groups': list(groups) or 'all', 'skipped': list(ctx.skipped),
            'scenarios': scenarios, 'reference_law': REFERENCE_LAW.label + ' (step reference, '
            'paper sliding law)', 'wall_s': time.monotonic() - t0}
    write_report(ctx, criteria, out, meta, plots=not args.no_plots, say=say, started=t0)
    lines = summary_lines(criteria)
    print(f'{prog}: {lines[0]} ({meta["wall_s"]:.0f} s)')
    for line in lines[1:]:
        print(line)
    for line in ctx.skipped:
        print(f'not scored: {line}')
    print(f'report: {out / "report.md"}, {out / "report.html"}, {out / "report.json"}')
    return 0 if all(c.passed for c in criteria) else 1


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    return run_check(args, 'ewb-check', argv)


if __name__ == '__main__':
    sys.exit(main())
