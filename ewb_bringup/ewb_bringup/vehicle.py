"""``ewb-bringup --vehicle``: the car through the ROS 2 nodes, as separate processes.

Nodes: ``ewb-vehicle`` (the car and its four corner plants, serving each corner's topics as a
corner plant node does), ``ewb-abs`` (distribution and anti-lock law on the wheel-speed
readings), four unchanged ``ewb-controller`` nodes in the corners' namespaces (their demand
from the ABS), the recorder (every corner's and the car's topics) and, with ``--live``, the
live view. The stop's options are ``ewb-sim vehicle``'s, read and checked by the same code
(:func:`ewb_vehicle.spec.spec_from_options`): a bad one is one line, exit 2, nothing started.

Order of events as ``ewb-bringup`` runs a corner scenario (:mod:`ewb_bringup.run`): every node
starts at once; once every reader has matched every writer the vehicle is started; a node that
dies unplanned stops the run (exit 1, naming it); the run ends when the vehicle says
``finished`` (the car at rest); every node stops, the recorder last; ``metrics.json`` (the keys
of ``ewb-sim vehicle``), ``trace.csv`` and ``plot.png`` come from the bag, ``faults.json`` too
with ``--fault``.

Corner faults (``--fault fl/kill:controller@T``, ...): the controller's own (``lie``) go to it,
the plants' own ports to the vehicle node, and a controller killed or stopped is the
launcher's - in lockstep at the exact simulated instant: the vehicle node holds there
(``lockstep_holds_s``), the controller is signalled, the vehicle stops (or starts again)
waiting for that corner's commands, and is resumed (:class:`VehicleFaults`).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ewb_msgs_py import interface as ifc

__all__ = ['main_vehicle', 'build_vehicle_parser', 'VehicleFaults', 'vehicle_commands',
           'VEHICLE', 'ABS']

VEHICLE, ABS = '/ewb_vehicle', '/ewb_abs'
CORNERS = ifc.CORNERS


def build_vehicle_parser() -> argparse.ArgumentParser:
    from ewb_sim.vehicle_cli import EPILOG, add_vehicle_arguments
    parser = argparse.ArgumentParser(
        prog='ewb-bringup --vehicle', description='One straight-line stop of the car through '
        'the ROS 2 nodes: the vehicle node (the car and its four corner plants), the ABS node '
        'and four controllers; writes metrics.json, trace.csv and plot.png from what came '
        'over the topics, as ewb-sim vehicle writes them offline.', epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_vehicle_arguments(parser)
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='lockstep: deterministic, simulated time; realtime: wall-clock '
                        'schedule [%(default)s]')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory (new '
                        'or empty, unless --overwrite)')
    parser.add_argument('--overwrite', action='store_true',
                        help='write into an existing --out that is not empty')
    parser.add_argument('--record', default=None, metavar='DIR',
                        help='keep the recording as this bag directory (must not exist)')
    parser.add_argument('--record-all', action='store_true',
                        help="record every corner's topics too (encoders, commands, "
                        "estimates): the outputs need only the car's, the clamp forces, the "
                        'motor reports and the demands, and each reader costs its writer')
    parser.add_argument('--timeout', type=float, default=600.0, metavar='S',
                        help='give up (exit 1) after this much wall time [%(default)s]')
    parser.add_argument('--live', nargs='?', const=8765, default=None, type=int,
                        metavar='PORT', help='also serve every topic live to Foxglove '
                        '(ewb-live on PORT, default 8765)')
    parser.add_argument('--no-plot', action='store_true', help='skip plot.png')
    return parser


def _say(msg: str) -> None:
    print(f'ewb-bringup: {msg}', file=sys.stderr, flush=True)


def _param_args(params: dict[str, Any]) -> list[str]:
    """``-p`` arguments; every text as a quoted YAML string (``true``, ``0.6``, ``''`` stay
    text)."""
    out = []
    for k, v in params.items():
        if isinstance(v, bool):
            text = 'true' if v else 'false'
        elif isinstance(v, str):
            text = json.dumps(v)
        else:
            text = repr(v)
        out += ['-p', f'{k}:={text}']
    return out


class VehicleFaults:
    """The launcher's part of a vehicle's corner faults: controllers killed (``kill``) or
    stopped (``stop``, continued at T+D), in lockstep at the simulated instant - the vehicle
    holds there, the action runs, the vehicle's ``lockstep_awaits`` drops (or takes back) that
    corner, the vehicle is resumed; in realtime at the wall-clock instant after the start."""

    def __init__(self, faults: list[Any], mode: str, procs: Any, watch: Any) -> None:
        from ewb_bringup.faults import _Action
        self.mode, self.procs, self.watch = mode, procs, watch
        self.awaits = {f'{c}/command' for c in CORNERS}
        self.dead: set[str] = set()
        self.frozen: set[str] = set()
        self.log: list[tuple[float, str]] = []
        self.actions: list[Any] = []
        for f in faults:
            if f.kind not in ('kill', 'stop') or f.target != 'controller':
                continue
            for corner in [f.corner] if f.corner else CORNERS:
                if f.kind == 'kill':
                    self.actions.append(_Action(f.start_ns, 'vehicle',
                                                functools.partial(self._kill, corner), str(f)))
                elif f.end_ns is not None:
                    self.actions.append(_Action(f.start_ns, 'vehicle',
                                                functools.partial(self._stop, corner), str(f)))
                    self.actions.append(_Action(f.end_ns, 'vehicle',
                                                functools.partial(self._cont, corner), str(f)))
        self.actions.sort(key=lambda a: a.at_ns)
        self._done: set[int] = set()
        self._held_seen: set[int] = set()
        self._t_run: float | None = None

    def holds(self) -> str:
        from ewb_bringup.faults import lockstep_holds
        return lockstep_holds(self.actions, 'vehicle') if self.mode == 'lockstep' else ''

    def _kill(self, corner: str) -> None:
        name = f'{corner}_controller'
        at = time.time()
        self.procs.signal(name, signal.SIGKILL)
        self.procs.wait(name, 10.0)
        self.dead.add(corner)
        self.log.append((at, f'{corner}/controller killed'))
        self.awaits.discard(f'{corner}/command')

    def _stop(self, corner: str) -> None:
        name = f'{corner}_controller'
        at = time.time()
        self.procs.signal(name, signal.SIGSTOP)
        self.procs.wait_stopped(name, 10.0)
        self.frozen.add(corner)
        self.log.append((at, f'{corner}/controller stopped'))
        self.awaits.discard(f'{corner}/command')

    def _cont(self, corner: str) -> None:
        self.procs.signal(f'{corner}_controller', signal.SIGCONT)
        self.frozen.discard(corner)
        self.log.append((time.time(), f'{corner}/controller continued'))
        if corner not in self.dead:
            self.awaits.add(f'{corner}/command')

    def _set_awaits(self) -> None:
        if self.mode == 'lockstep':
            self.watch.set_parameters(VEHICLE, {'lockstep_awaits': ','.join(sorted(self.awaits))})

    def poll(self) -> None:
        if self.mode == 'lockstep':
            st = self.watch.latest.get(VEHICLE)
            held = st.values.get('held_at_s') if st is not None else None
            if held is None:
                return
            at_ns = int(round(float(held) * 1e9))
            if at_ns in self._held_seen:
                return
            self._held_seen.add(at_ns)
            for i, a in enumerate(self.actions):
                if a.at_ns == at_ns and i not in self._done:
                    self._done.add(i)
                    a.run()
            self._set_awaits()
            self.watch.trigger(VEHICLE, 'resume')
            return
        if self._t_run is None:
            self._t_run = time.monotonic()
        now_ns = int((time.monotonic() - self._t_run) * 1e9)
        for i, a in enumerate(self.actions):
            if i not in self._done and a.at_ns <= now_ns:
                self._done.add(i)
                a.run()

    def release(self) -> None:
        for corner in list(self.frozen):
            self._cont(corner)

    def expected_death(self, name: str) -> bool:
        return name in {f'{c}_controller' for c in self.dead}

    def killed(self) -> list[str]:
        return [f'{c}/controller' for c in sorted(self.dead)]


def recorded_topics(every: bool = False) -> str:
    """The recorder's ``topics``: what the outputs are computed from (the trace's topics), or
    (``every``) every corner's topic and the car's. Each further reader costs its writer as
    much as the reader (shared memory: a copy and a wake-up per sample), so the run records
    only what it uses unless asked: the encoders, commands and estimates are another 20
    samples per period."""
    from ewb_sim.vehicle_trace import TRACE_TOPICS
    topics = [*ifc.CORNER_TOPICS, *ifc.VEHICLE_CORNER_TOPICS, *ifc.VEHICLE_TOPICS] if every \
        else list(TRACE_TOPICS)
    return ','.join([*topics, ifc.DIAGNOSTICS, ifc.CLOCK])


def vehicle_commands(spec: Any, mode: str, bag: Path, faults: VehicleFaults,
                     live_port: int | None = None, cpu_latency_us: int | None = None,
                     record_all: bool = False) -> dict[str, list[str]]:
    """Every node's command line."""
    from ewb_bringup.faults import node_faults
    from ewb_bringup.processes import find_executable
    from ewb_bringup.run import LOCKSTEP_PATIENCE_S, REALTIME_PRIORITY
    from ewb_runtime.faults import parse_faults
    rt = mode == 'realtime'
    loop: dict[str, Any] = {'realtime_priority': REALTIME_PRIORITY} if rt else \
        {'lockstep_timeout_s': LOCKSTEP_PATIENCE_S}
    latency = cpu_latency_us if cpu_latency_us is not None else (0 if rt else -1)
    if latency >= 0:
        loop['cpu_latency_us'] = latency
    options = spec.parameters()
    schedule = parse_faults(list(spec.faults))
    ros = ['--ros-args', '--log-level', 'warn']
    holds = faults.holds()
    out = {'vehicle': [str(find_executable('ewb_vehicle', 'vehicle')), *ros, *_param_args({
        **options, **loop, 'mode': mode, 'autostart': False, 'linger': True,
        **({'lockstep_holds_s': holds} if holds else {})})],
        'abs': [str(find_executable('ewb_vehicle', 'abs')), *ros, *_param_args({
            **options, **loop, 'mode': mode})]}
    for c in CORNERS:
        own = node_faults(schedule, c)['controller']
        out[f'{c}_controller'] = [
            str(find_executable('ewb_controller', 'controller')), *ros, '-r', f'__ns:=/{c}',
            *_param_args({**loop, 'controller': spec.controller, 'estimator': 'taylor',
                          'sliding_law': spec.sliding_law, 'reference': spec.reference,
                          'mode': mode, 'rate_hz': float(spec.rate_hz), 'demand_source': ABS,
                          **({'params_file': spec.ewb_params} if spec.ewb_params else {}),
                          **({'faults': own} if own else {})})]
    if live_port is not None:
        live: dict[str, Any] = {'port': int(live_port), 'corners': ','.join(CORNERS),
                                'mode': mode, 'topics': recorded_topics(every=True)}
        if rt:
            live['realtime_priority'] = REALTIME_PRIORITY - 20
        out['live'] = [str(find_executable('ewb_recorder', 'live')), *ros, *_param_args(live)]
    rec: dict[str, Any] = {'output': str(bag), 'corners': ','.join(CORNERS),
                           'topics': recorded_topics(record_all)}
    if rt:
        rec['realtime_priority'] = REALTIME_PRIORITY - 10
    out['recorder'] = [str(find_executable('ewb_recorder', 'recorder')), *ros, *_param_args(rec)]
    return out


def _needs(record_all: bool) -> list[tuple[str, str, set[str]]]:
    """Who must read and write what before the vehicle starts: (topic, 'sub'/'pub', nodes)."""
    rec = {'/ewb_recorder'}
    every = rec if record_all else set()
    needs = [(ifc.WHEEL_SPEED, 'sub', {ABS, *rec}), (ifc.ODOMETRY, 'sub', rec)]
    for c in CORNERS:
        t = lambda name, c=c: ifc.topic_in(c, name)  # noqa: E731
        ctrl = t('ewb_controller')
        needs += [(t(ifc.ENCODER), 'sub', {ctrl, *every}),
                  (t(ifc.MOTOR_VOLTAGE), 'sub', {VEHICLE, *every}),
                  (t(ifc.MOTOR_VOLTAGE), 'pub', {ctrl}), (t(ifc.CLAMP_FORCE_DEMAND), 'pub', {ABS}),
                  (t(ifc.CLAMP_FORCE_DEMAND), 'sub', {ctrl, *rec}),
                  (t(ifc.CLAMP_FORCE), 'sub', rec), (t(ifc.TYRE), 'sub', rec)]
    return needs


def _unmatched(watch: Any, nodes: list[str]) -> list[str]:
    """Writers of ``nodes`` that have not matched every reader the graph shows (each node
    reports ``readers:<topic>`` in its status), and the recorder's readers likewise."""
    from ewb_runtime.node import READERS_PREFIX, WRITERS_PREFIX
    missing = []
    for fqn in nodes:
        st = watch.latest.get(fqn)
        if st is None:
            missing.append(f'{fqn}: no status yet')
            continue
        for key, value in st.values.items():
            if key.startswith(READERS_PREFIX):
                topic, want = key[len(READERS_PREFIX):], watch.subscribers
            elif key.startswith(WRITERS_PREFIX) and fqn == '/ewb_recorder':
                topic, want = key[len(WRITERS_PREFIX):], watch.publishers
            else:
                continue
            if int(value) < want(topic):
                missing.append(f'{fqn} matches {value} of the {want(topic)} peers of {topic}')
    return missing


def _wait_connected(watch: Any, procs: Any, deadline: float, check: Callable[[], None],
                    record_all: bool = False) -> None:
    from ewb_bringup.run import _check_dead, _Failure
    nodes = [VEHICLE, ABS, '/ewb_recorder', *(ifc.topic_in(c, n) for c in CORNERS
                                              for n in ('ewb_plant', 'ewb_controller'))]
    while True:
        check()
        _check_dead(procs, 'before the run')
        missing = []
        for topic, kind, who in _needs(record_all):
            have = watch.subscriber_nodes(topic) if kind == 'sub' else \
                watch.publisher_nodes(topic)
            if not who <= have:
                missing.append(f'{", ".join(sorted(who - have))} not yet '
                               f'{"reading" if kind == "sub" else "writing"} {topic}')
        if not missing:
            missing = _unmatched(watch, nodes)
            if not missing:
                return
        if time.monotonic() > deadline:
            raise _Failure(f'nodes did not connect: {"; ".join(missing[:3])}')
        watch.poll(0.02)


def main_vehicle(argv: Sequence[str]) -> int:
    from ewb_sim.spec import SpecError, out_dir_ok
    from ewb_sim.vehicle_cli import spec_from_vehicle_args
    parser = build_vehicle_parser()
    args = parser.parse_args(list(argv))
    try:
        out = out_dir_ok(args.out, overwrite=args.overwrite)
        spec = spec_from_vehicle_args(args)
        if spec.actuator != 'ewb':
            raise SpecError(f'--actuator={spec.actuator!r}: the nodes run EWB corners '
                            '(the ideal actuator is offline only: ewb-sim vehicle)')
    except SpecError as exc:
        exc.exit(parser.prog)
    if args.live is not None and not 0 <= args.live <= 65535:
        parser.error(f'--live={args.live}: a TCP port is 0..65535')
    if args.record is not None and Path(args.record).exists():
        parser.error(f'--record={args.record!r}: exists already (a bag is never overwritten)')
    from ewb_bringup.progress import Progress
    from ewb_vehicle.run import stop_steps
    longest = stop_steps(spec.make_vehicle(), spec.period_s, spec.max_time_s) * spec.period_s
    progress = Progress(sys.stdout, longest)
    try:
        return run_vehicle(spec, args.mode, out, args.timeout,
                           Path(args.record) if args.record else None, progress, args.live,
                           not args.no_plot, args.record_all)
    finally:
        progress.close()


def run_vehicle(spec: Any, mode: str, out: Path, timeout_s: float, record: Path | None,
                progress: Callable[[dict[str, Any]], None], live_port: int | None = None,
                plot: bool = True, record_all: bool = False) -> int:
    """Run the stop ``spec`` through the nodes; outputs into ``out``. Returns the exit code: 0,
    1 on any failure, 130 when interrupted (the nodes stopped, the outputs of what was
    recorded)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from ewb_bringup.processes import NodeProcesses, describe_exit
    from ewb_bringup.run import (NO_SAFETY_ROLE, RUN_ENDINGS, _check_dead, _Failure, _Signals,
                                 how_the_run_ended)
    from ewb_bringup.watch import GraphWatch
    from ewb_runtime.faults import parse_faults
    from ewb_runtime.middleware import choose_middleware
    from ewb_runtime.process import TEARDOWN_STALLED_EXIT
    out.mkdir(parents=True, exist_ok=True)
    bag = record if record is not None else out / f'.bag-{time.time_ns()}'
    procs = NodeProcesses(out)
    status, died = 0, False
    signals = _Signals()
    choose_middleware()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    watch: Any = None
    faults: Any = None
    lost: dict[str, Any] = {}
    codes: dict[str, Any] = {}
    timing: dict[str, Any] = {}
    try:
        watch = GraphWatch()
        faults = VehicleFaults(parse_faults(list(spec.faults)), mode, procs, watch)
        for name, argv in vehicle_commands(spec, mode, bag, faults, live_port,
                                           record_all=record_all).items():
            procs.start(name, argv)
        deadline = time.monotonic() + timeout_s
        _wait_connected(watch, procs, deadline, signals.check, record_all)
        signals.check()
        watch.trigger(VEHICLE, 'start')
        t_run = time.monotonic()
        drivers = {'vehicle': faults}
        while not _finished(watch):
            signals.check()
            watch.poll(0.02 if mode == 'realtime' else 0.002)
            faults.poll()
            _check_dead(procs, 'during the run', drivers, lost, _say)
            if time.monotonic() > deadline:
                raise _Failure(f'timed out after {timeout_s:g} s')
            if VEHICLE in watch.latest:
                progress({'wall_s': time.monotonic() - t_run,
                          'plants': {VEHICLE: watch.latest[VEHICLE].values}})
    except RUN_ENDINGS as exc:
        status, died = how_the_run_ended(exc, _say)
    finally:
        signals.armed = False
        progress({'done': True})
        if faults is not None:
            faults.release()
        codes = procs.stop([[n for n in procs.procs if n != 'recorder']])
        finals = dict(watch.latest) if watch is not None else {}
        if watch is not None:
            watch.close()
        rclpy.try_shutdown()
    for n, c in codes.items():
        if c == TEARDOWN_STALLED_EXIT:
            _say(f"node {n}: the middleware's teardown stalled after its outputs were "
                 f'flushed; ended by its SIGALRM (stacks in {procs.log_path(n)})')
    bad = {n: c for n, c in codes.items() if c not in (0, -2, TEARDOWN_STALLED_EXIT)
           and not (faults is not None and faults.expected_death(n)) and n not in lost}
    if bad and not died:
        for n, c in bad.items():
            _say(f'node {n} ended abnormally: {describe_exit(c)} (log: {procs.log_path(n)})')
        status = 1
    if (bag / 'metadata.yaml').is_file():
        timing = _write_outputs(spec, mode, bag, out, finals, faults, plot)
    elif status == 0:
        _say(f'no bag was written at {bag} (recorder log: {procs.log_path("recorder")})')
        status = 1
    for n in lost:
        if n in NO_SAFETY_ROLE:
            _say(f'{n} died during the run ({describe_exit(lost[n])}); the run went on')
            status = status or 1
    if timing:
        (out / 'timing.json').write_text(json.dumps(timing, indent=2) + '\n')
    if record is None:
        shutil.rmtree(bag, ignore_errors=True)
    signals.restore()
    return status


def _finished(watch: Any) -> bool:
    st = watch.latest.get(VEHICLE)
    return st is not None and st.message == 'finished'


def _write_outputs(spec: Any, mode: str, bag: Path, out: Path, finals: dict[str, Any],
                   faults: Any, plot: bool) -> dict[str, Any]:
    """The outputs from the bag (and the nodes' last statuses): returns timing.json's
    figures."""
    from rclpy.serialization import deserialize_message
    from ewb_recorder.bag import read_raw
    from ewb_runtime.reporter import ONSET_PREFIX
    from ewb_sim.faultfig import write_fault_figures
    from ewb_sim.vehicle_cli import vehicle_fault_figures, write_vehicle_outputs
    from ewb_sim.vehicle_trace import VehicleTraceAssembler
    asm = VehicleTraceAssembler(spec)
    recorded: dict[str, dict[str, str]] = {}
    for topic, _, data in read_raw(bag, log_time_order=False):
        if topic == ifc.DIAGNOSTICS:
            for st in deserialize_message(data, ifc.DiagnosticArray).status:
                recorded[st.name] = {kv.key: kv.value for kv in st.values}
        else:
            asm.add(topic, data)
    trace = asm.trace()
    if not len(trace):
        _say('no complete control period in the bag')
        return {}
    write_vehicle_outputs(out, spec, trace, plot, prog=f'ewb-bringup ({mode})')
    if spec.faults:
        onsets: dict[str, float] = {}
        counts: dict[str, dict[str, int]] = {}
        for c in CORNERS:
            for role in ('plant', 'controller'):
                values = recorded.get(ifc.topic_in(c, f'ewb_{role}'), {})
                onsets.update({f'{c}/{role}:{k[len(ONSET_PREFIX):]}': float(v)
                               for k, v in values.items() if k.startswith(ONSET_PREFIX)})
                counts[f'{c}/{role}'] = {k: int(float(v)) for k, v in values.items()
                                         if v.lstrip('-').replace('.', '', 1).isdigit()}
        killed = faults.killed() if faults is not None else []
        write_fault_figures(out / 'faults.json',
                            vehicle_fault_figures(spec, trace, onsets, counts, killed))
    vehicle = finals.get(VEHICLE)
    values = vehicle.values if vehicle is not None else recorded.get(VEHICLE, {})
    timing: dict[str, Any] = {'periods': len(trace)}
    for key in ('late', 'steps', 'own_stalls'):
        timing[key] = int(float(values.get(key, 0)))    # a counter is there once it counts
    wall = float(values.get('run_wall_s', 'nan'))
    timing['run_wall_s'] = wall
    sim = (len(trace) - 1) * spec.period_s
    timing['sim_s'] = sim
    timing['real_time_factor'] = sim / wall if wall > 0 and math.isfinite(wall) else None
    return timing
