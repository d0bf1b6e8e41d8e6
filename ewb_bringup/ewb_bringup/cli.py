"""``ewb-bringup``: run a scenario through the ROS 2 nodes, as separate processes.

Exit codes: 0 success, 1 a node failed or the run did not complete, 2 invalid options (nothing
started, nothing written).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Sequence

from ewb_runtime.entry import single_threaded_blas

# Before anything imports numpy (see there); the nodes inherit it.
single_threaded_blas()

from ewb_bringup.progress import Progress  # noqa: E402
from ewb_bringup.run import LOCKSTEP_PATIENCE_S, Scenario, run_scenario  # noqa: E402
from ewb_runtime.config import PacerConfig  # noqa: E402
from ewb_bringup.scenario import corner_list, corner_specs  # noqa: E402
from ewb_sim.spec import (EXTERNAL, RunSpec, SpecError, add_run_arguments,  # noqa: E402
                          external_controller, out_dir_ok)

__all__ = ['main', 'build_parser', 'LIVE_PORT']

#: The live view's port when ``--live`` names none (Foxglove's usual one).
LIVE_PORT = 8765


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ewb-bringup', description='Run a scenario through the ROS 2 nodes (separate '
        'processes) and write its metrics.json and trace.csv from what came over the topics.',
        epilog='Per-corner values: --mu fl=0.6,fr=0.6,rl=0.3,rr=0.3 (a corner not named gets '
        'the default); a plain value applies to every corner.')
    from ewb_runtime.signals import version_of
    parser.add_argument('--version', action='version', version=version_of('ewb_bringup'))
    parser.add_argument('--vehicle', action='store_true',
                        help="the car instead: vehicle node, ABS node and four controllers, "
                        "with ewb-sim vehicle's options (ewb-bringup --vehicle --help)")
    add_run_arguments(parser, per_corner=True)
    from ewb_controller.factory import controller_names
    for action in parser._actions:
        if action.dest == 'controller':
            # The node runs every law but the one that needs the full state at ~50 kHz.
            names = [n for n in controller_names() if n != 'full-smc']
            action.help = (f'control law: one of {", ".join(names)}, a plug-in '
                           'package.module:Class (the controller node imports it), or external'
                           '[:NODE] - a controller node you run yourself, any language: '
                           'ewb-bringup starts everything else and waits (--timeout) for a '
                           'writer on ewb/motor_voltage (that node, or the first) to answer '
                           'the encoder [%(default)s]')
    parser.add_argument('--corners', default='', metavar='LIST',
                        help='corner namespaces, e.g. fl,fr,rl,rr (default: one corner, no '
                        'namespace: the topics are /ewb/...)')
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='lockstep: deterministic, simulated time; realtime: wall-clock '
                        'schedule [%(default)s]')
    parser.add_argument('--cpu-latency-us', type=int, default=None, metavar='US',
                        help='the CPU wake-up latency the loops ask of the kernel while they '
                        'run (/dev/cpu_dma_latency, system-wide; 0: idle CPUs poll instead of '
                        'halting, which costs their power); -1: ask nothing [0 in realtime, '
                        '-1 in lockstep]')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory (new '
                        'or empty, unless --overwrite)')
    parser.add_argument('--overwrite', action='store_true',
                        help='write into an existing --out that is not empty (its files of the '
                        'names written are replaced)')
    parser.add_argument('--record', default=None, metavar='DIR',
                        help='keep the recording of every topic as this bag directory '
                        '(rosbag2 layout, MCAP; must not exist)')
    parser.add_argument('--no-plot', action='store_true', help='skip plot.png')
    parser.add_argument('--lockstep-patience', type=float, default=LOCKSTEP_PATIENCE_S,
                        metavar='S', help='lockstep: wall time a node waits for an input or '
                        'an answer before it goes on without it and says so (a stuck peer, '
                        'e.g. your own controller) [%(default)s]')
    parser.add_argument('--timeout', type=float, default=600.0, metavar='S',
                        help='give up (exit 1) after this much wall time [%(default)s]')
    parser.add_argument('--live', nargs='?', const=LIVE_PORT, default=None, type=int,
                        metavar='PORT', help='also serve every topic live to Foxglove '
                        f'(ewb-live, a WebSocket server on PORT, default {LIVE_PORT}; '
                        'connect with "Foxglove WebSocket" to ws://127.0.0.1:PORT)')
    return parser


def _check_external(specs: dict[str, RunSpec], external: str) -> None:
    """Faults the suite's controller acts out, or that need its process, cannot hit a
    controller the suite did not start."""
    from ewb_runtime.faults import parse_faults
    for f in parse_faults(next(iter(specs.values())).faults):
        if f.kind == 'lie' or (f.target == 'controller' and f.kind in ('kill', 'stop')):
            raise SpecError(f'--fault={f.text!r}: the controller is external (ewb-bringup did '
                            'not start it, so it cannot kill, stop or make it lie)')
        if f.kind == 'rogue-voltage' and f.spoof and not external:
            raise SpecError(f"--fault={f.text!r}: spoofing needs the controller's name "
                            '(--controller external:NODE)')


def _say(msg: str) -> None:
    print(f'ewb-bringup: {msg}', file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    given = list(sys.argv[1:] if argv is None else argv)
    if '--vehicle' in given:
        from ewb_bringup.vehicle import main_vehicle
        return main_vehicle([a for a in given if a != '--vehicle'])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        external = external_controller(args.controller)
        if external is not None:
            args.controller = 'asmc'        # what the options are checked with; not started
        out = out_dir_ok(args.out, overwrite=args.overwrite)
        corners = corner_list(args.corners)
        specs = corner_specs(args, corners, {'mu': float, 'mu_profile': str, 'eta': float,
                                             'force': float, 'demand': str})
        if external is not None:
            _check_external(specs, external)
            label = EXTERNAL + (f':{external}' if external else '')
            specs = {ns: dataclasses.replace(spec, controller=label)
                     for ns, spec in specs.items()}
        for ns, spec in specs.items():
            if spec.controller == 'full-smc':
                raise SpecError('--controller=full-smc: needs the full state at ~50 kHz; '
                                'offline only (ewb-sim run)')
            if spec.voltage_profile is not None:
                raise SpecError('--voltage-profile: offline only (ewb-sim run)')
    except SpecError as exc:
        exc.exit(parser.prog)
    if args.cpu_latency_us is not None and not -1 <= args.cpu_latency_us <= 1_000_000:
        parser.error(f'--cpu-latency-us={args.cpu_latency_us}: -1 (none) or 0..1000000 us')
    low, high = PacerConfig.__dataclass_fields__['lockstep_timeout_s'].metadata['range']
    if not low <= args.lockstep_patience <= high:
        parser.error(f'--lockstep-patience={args.lockstep_patience:g}: {low:g} to {high:g} s')
    if args.live is not None and not 0 <= args.live <= 65535:
        parser.error(f'--live={args.live}: a TCP port is 0..65535')
    if args.record is not None and Path(args.record).exists():
        parser.error(f'--record={args.record!r}: exists already (a bag is never overwritten)')
    demand = {ns: spec.demand_profile for ns, spec in specs.items()}
    sc = Scenario(specs, args.mode, demand, args.cpu_latency_us, external)
    sc.plot = not args.no_plot
    sc.lockstep_patience_s = args.lockstep_patience
    record = Path(args.record) if args.record is not None else None

    # On a terminal: one line of simulated time, real-time factor, late periods; else quiet.
    progress = Progress(sys.stdout, max(float(s.duration_s) for s in specs.values()))
    try:
        return run_scenario(sc, out, args.timeout, record, _say, progress, args.live)
    finally:
        progress.close()


if __name__ == '__main__':
    sys.exit(main())
