"""Run a scenario through the ROS nodes: start, supervise, stop, then write the outputs.

Order of events, and what happens when something breaks:

1. Every node starts at once, each corner's plant, controller and demand player in the corner's
   namespace, one recorder for all corners (it is the collector: the control topics are written
   to a bag as they arrive, never held in this process), and in lockstep with several corners
   the clock authority. A node that dies before the run starts stops everything at once.
2. When the graph is connected (every reader matched) the plants are started.
3. While the run lasts, a node that dies (any exit) is a fault: the survivors are stopped at
   once, plants first - before anything is written - and the launcher exits 1 naming the node
   and its exit status or signal.
4. At the end (every plant said ``finished``; its end-of-run marker tells the controller the
   silence to come is no fault) every node stops at once, the recorder last (the bag holds
   every node's final status).
5. The outputs - ``metrics.json``, ``trace.csv`` (``trace_<corner>.csv`` with several corners),
   ``timing.json`` - are computed from the bag, exactly as ``ewb-bag metrics`` does.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable

from ewb_bringup.processes import NodeProcesses, describe_exit, find_executable
from ewb_msgs_py import interface as ifc
from ewb_sim.spec import RunSpec

__all__ = ['Scenario', 'run_scenario', 'REALTIME_PRIORITY']

#: SCHED_FIFO priority asked for the plants' and controllers' loops in realtime mode.
REALTIME_PRIORITY = 50
#: The demand players' lookahead when several corners run in lockstep, s (the player's own
#: default, 0.02 s, stands for one corner). /clock is then the slowest corner's time, passed on
#: by the clock authority every 5 ms, so the lookahead is all the slack a corner has before it
#: waits for its demand: with 0.02 s the corners kept catching up with each other, each wait a
#: wake-up more for the controller. 0.1 s ran four corners 4-12 % faster (2026-12-14, runs
#: alternated: 0.53-0.54x -> 0.55-0.57x, and 0.53-0.56x -> 0.59-0.60x with the recorder's
#: take batching; one corner: no difference). Every corner's run stays its offline run; the
#: players publish 101 samples at once at the start, which the lockstep readers hold.
CORNERS_LOOKAHEAD_S = 0.1
TIMING_KEYS_INT = ('late', 'steps', 'published', 'overrun_steps', 'refused_voltage',
                   'foreign_voltage', 'stale_voltage', 'clipped_commands', 'guarded_periods',
                   'failsafe_entries', 'failsafe_periods', 'own_stalls')
TIMING_KEYS_FLOAT = ('run_wall_s', 'rtt_p50_us', 'rtt_p99_us', 'rtt_max_us')


class Scenario:
    """What to run: corners (namespaces, ``''`` for none) and each corner's RunSpec."""

    def __init__(self, specs: dict[str, RunSpec], mode: str, demand: dict[str, str],
                 cpu_latency_us: int | None = None, external: str | None = None) -> None:
        from ewb_runtime.faults import parse_faults
        self.specs = specs
        #: An external controller: None (the suite starts its own), '' (the first writer on
        #: each corner's ewb/motor_voltage), or its node name (relative to the corner).
        self.external = external
        #: Also plot each corner's run (plot.png), as ewb-sim run does.
        self.plot = True
        #: Lockstep: wall time a node waits for what a period awaits before it goes on
        #: without it (and says so), s. Long by default: a loaded host must never be the
        #: reason; short where a stuck peer is what is being looked for.
        self.lockstep_patience_s = LOCKSTEP_PATIENCE_S
        self.mode = mode
        self.demand = demand          #: per corner: the demand player's profile spec
        self.corners = list(specs)
        first = specs[self.corners[0]]
        #: The fault schedule (every corner's spec carries the same one).
        self.faults = parse_faults(first.faults)
        self.fault_seed = first.fault_seed
        #: The loops' CPU latency request (their cpu_latency_us; -1: none). By default 0 in
        #: realtime, where the deadlines are; none in lockstep, where it would only buy speed
        #: with CPUs that spin (system-wide) for every test run.
        self.cpu_latency_us = (cpu_latency_us if cpu_latency_us is not None
                               else 0 if mode == 'realtime' else -1)


def _ros_args(ns: str, params: dict[str, Any]) -> list[str]:
    args = ['--ros-args', '--log-level', 'warn']
    if ns:
        args += ['-r', f'__ns:=/{ns}']
    for k, v in params.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, float):
            v = repr(v)
        elif isinstance(v, str) and (v[:1].isdigit() or not v):
            v = f'"{v}"'          # a number-like string stays a string; rcl needs '""' for ''
        args += ['-p', f'{k}:={v}']
    return args


def _params_file(spec: RunSpec, out_dir: Path, name: str, plant: bool) -> dict[str, Any]:
    """``params_file`` for a node: the spec's own file, or one written with the spec's
    overrides (``--set``, ``--supply-limit``, and ``--kc`` for the plant only)."""
    if not (spec.param_overrides or spec.supply_limit_V is not None
            or (plant and spec.plant_caliper_stiffness_N_m is not None)):
        return {'params_file': spec.params_path} if spec.params_path else {}
    import yaml
    params = spec.plant_params() if plant else spec.params()
    values = {k: [list(row) for row in v] if isinstance(v, tuple) else v
              for k, v in params.as_dict().items()}
    path = out_dir / f'{name}_params.yaml'
    path.write_text("# Written by ewb-bringup: the run's parameter file with its overrides.\n"
                    + yaml.safe_dump(values, sort_keys=False))
    return {'params_file': str(path)}


#: Lockstep under the launcher: a period waits this long of wall time before it goes on without
#: what it awaits. The launcher itself tells the nodes what no longer comes (a peer it killed),
#: and stops the run when a node dies unplanned: a wait is never cut short by the wall clock.
LOCKSTEP_PATIENCE_S = 120.0


def node_commands(sc: Scenario, record_dir: Path, live_port: int | None = None,
                  out_dir: Path | None = None,
                  drivers: dict[str, Any] | None = None) -> dict[str, list[str]]:
    from ewb_bringup.faults import node_faults
    rt = sc.mode == 'realtime'
    several = len(sc.corners) > 1
    out: dict[str, list[str]] = {}
    out_dir = out_dir if out_dir is not None else record_dir.parent
    for ns in sc.corners:
        spec = sc.specs[ns]
        tag = f'{ns}_' if ns else ''
        # The loops: SCHED_FIFO in realtime, and idle CPUs kept polling while they run where
        # asked (a halted vCPU here wakes late: see Scenario.cpu_latency_us).
        prio: dict[str, Any] = {'realtime_priority': REALTIME_PRIORITY} if rt else \
            {'lockstep_timeout_s': sc.lockstep_patience_s}
        if sc.cpu_latency_us >= 0:
            prio['cpu_latency_us'] = sc.cpu_latency_us
        own = node_faults(sc.faults, ns)
        driver = drivers.get(ns) if drivers else None

        def faults(node: str) -> dict[str, Any]:
            f: dict[str, Any] = {}
            if own.get(node):
                f['faults'] = own[node]
                if node != 'controller':
                    f['fault_seed'] = sc.fault_seed
            holds = driver.holds(node) if driver is not None else ''
            if holds:
                f['lockstep_holds_s'] = holds
            return f
        out[f'{tag}plant'] = [str(find_executable('ewb_plant', 'plant')), *_ros_args(ns, {
            **_params_file(spec, out_dir, f'{tag}plant', True), **prio,
            'pad_mu': spec.mu_profile, 'screw_efficiency': float(spec.eta),
            'rate_hz': float(spec.rate_hz), 'mode': sc.mode,
            'duration_s': float(spec.duration_s), 'autostart': False, 'linger': True,
            'clock': 'corner' if several else 'global', **faults('plant'),
            **({} if sc.external is None else {'command_source': sc.external})})]
        if sc.external is None:
            law = {**_params_file(spec, out_dir, f'{tag}controller', False), **prio,
                   'controller': spec.controller, 'estimator': spec.estimator,
                   'sliding_law': spec.sliding_law, 'reference': spec.reference,
                   'supply_measurement': spec.params().supply_emf_V > 0
                   or bool(spec.params().supply_emf_profile),
                   'mode': sc.mode, 'rate_hz': float(spec.rate_hz), **faults('controller')}
            out[f'{tag}controller'] = [str(find_executable('ewb_controller', 'controller')),
                                       *_ros_args(ns, law)]
        out[f'{tag}demand'] = [str(find_executable('ewb_controller', 'demand')),
                               *_ros_args(ns, {
                                   'profile': sc.demand[ns], 'mode': sc.mode,
                                   # Lockstep: the control-rate grid; realtime: 50 Hz is plenty.
                                   'rate_hz': float(spec.rate_hz) if not rt else 50.0,
                                   # The controller's input, under a timeout: below the
                                   # loops, above the bag.
                                   **({'realtime_priority': REALTIME_PRIORITY - 5}
                                      if rt else {}),
                                   **({'lookahead_s': CORNERS_LOOKAHEAD_S}
                                      if several and not rt else {}),
                                   **({} if rt else {'lockstep_timeout_s':
                                                     sc.lockstep_patience_s,
                                                     'clock_reliable': True}),
                                   **faults('demand')})]
    if several and not rt:
        out['clock'] = [str(find_executable('ewb_bringup', 'clock')),
                        *_ros_args('', {'corners': ','.join(sc.corners)})]
    if live_port is not None:
        live: dict[str, Any] = {'port': int(live_port), 'corners': ','.join(sc.corners),
                                'mode': sc.mode}
        if rt:
            # Above ordinary processes (a starved reliable reader slows the writers' publishes),
            # below the loop and the bag.
            live['realtime_priority'] = REALTIME_PRIORITY - 20
        out['live'] = [str(find_executable('ewb_recorder', 'live')), *_ros_args('', live)]
    rec: dict[str, Any] = {'output': str(record_dir), 'corners': ','.join(c for c in sc.corners)}
    if rt:
        rec['realtime_priority'] = REALTIME_PRIORITY - 10    # the loop first, then the bag
    out['recorder'] = [str(find_executable('ewb_recorder', 'recorder')), *_ros_args('', rec)]
    return out


class _Failure(Exception):
    pass


class _Interrupted(Exception):
    """SIGINT or SIGTERM to the launcher: stop the nodes, write what was recorded, exit 130."""


#: What ends a run's loop early (the launcher's, one corner's or the vehicle's).
RUN_ENDINGS = (_Failure, RuntimeError, FileNotFoundError, _Interrupted)


def how_the_run_ended(exc: BaseException, say: Callable[[str], None]) -> tuple[int, bool]:
    """Say why the run's loop ended early; its exit status, and whether a node may have died
    (then the nodes' own exit codes are not reported again)."""
    if isinstance(exc, _Interrupted):
        say(f'interrupted by {exc}: stopping the nodes, writing what was recorded')
        return 130, True
    say(str(exc))
    return 1, isinstance(exc, _Failure)


class _Signals:
    """SIGINT/SIGTERM are noted, never acted on inside whatever line runs (a process being
    started, rclpy's own code): :meth:`check`, called where the launcher waits, raises
    :class:`_Interrupted` - once; during the stop and the outputs a signal is ignored. rclpy's
    own handler would shut its context down under the launcher's feet (the next graph call
    fails with 'context is invalid')."""

    def __init__(self) -> None:
        import signal
        self.fired: str | None = None
        self.armed = True
        self._previous = {sig: signal.signal(sig, self._handler)
                          for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handler(self, signum: int, frame: Any) -> None:
        import signal
        if self.fired is None:
            self.fired = signal.Signals(signum).name

    def check(self) -> None:
        if self.armed and self.fired is not None:
            self.armed = False
            raise _Interrupted(self.fired)

    def restore(self) -> None:
        import signal
        self.armed = False
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def run_scenario(sc: Scenario, out: Path, timeout_s: float, record: Path | None,
                 say: Callable[[str], None], progress: Callable[[dict[str, Any]], None],
                 live_port: int | None = None) -> int:
    """Run ``sc``; outputs into ``out``. Returns the exit code: 0, 1 on any failure, 130 when
    interrupted by SIGINT/SIGTERM (the nodes stopped, the outputs of what was recorded).

    ``progress`` gets the plants' latest diagnostics values about every 20 ms, and
    ``{'done': True}`` once the run loop ends. ``live_port``: also start ``ewb-live`` there.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from ewb_bringup.watch import GraphWatch
    from ewb_runtime.middleware import choose_middleware
    out.mkdir(parents=True, exist_ok=True)
    bag = record if record is not None else out / f'.bag-{time.time_ns()}'
    procs = NodeProcesses(out)
    status, died = 0, False
    t_begin = time.monotonic()
    phases: dict[str, float] = {}

    def mark(name: str) -> None:
        phases[name] = time.monotonic() - t_begin
    signals = _Signals()
    # The nodes' middleware settings, for the launcher's participant too; the nodes inherit them.
    choose_middleware()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    watch = None
    codes: dict[str, Any] = {}
    drivers: dict[str, Any] = {}
    lost: dict[str, Any] = {}            # nodes with no safety role that died: exit code
    t_run_wall = [math.nan]
    try:
        watch = GraphWatch()
        from ewb_bringup.faults import FaultDriver
        for ns in sc.corners:
            spec = sc.specs[ns]
            drivers[ns] = FaultDriver(sc.faults, ns, sc.mode, procs, watch,
                                      f'{ns}_' if ns else '', 1.0 / spec.rate_hz,
                                      spec.duration_s, say)
            drivers[ns].prepare()
        commands = node_commands(sc, bag, live_port, out, drivers)
        for name, argv in commands.items():
            procs.start(name, argv)
        mark('started_processes_s')
        deadline = time.monotonic() + timeout_s
        _wait_connected(sc, watch, procs, deadline, signals.check)
        mark('connected_s')
        for ns in sc.corners:
            signals.check()
            watch.start(ifc.topic_in(ns, 'ewb_plant'))
        if sc.external is not None:
            _wait_first_answers(sc, watch, procs, deadline, signals.check)
        mark('run_started_s')
        t_run = time.monotonic()
        t_run_wall[0] = time.time()
        plants = {ns: ifc.topic_in(ns, 'ewb_plant') for ns in sc.corners}

        def done(ns: str) -> bool:
            return _said(watch, plants[ns], 'finished') or drivers[ns].finished()
        while not all(done(ns) for ns in sc.corners):
            signals.check()
            watch.poll(0.02 if sc.mode == 'realtime' else 0.002)
            for d in drivers.values():
                d.poll()
            _check_dead(procs, 'during the run', drivers, lost, say)
            if time.monotonic() > deadline:
                raise _Failure(f'timed out after {timeout_s:g} s')
            progress({'wall_s': time.monotonic() - t_run, 'plants': {
                p: watch.latest[p].values for p in plants.values() if p in watch.latest}})
    except RUN_ENDINGS as exc:
        status, died = how_the_run_ended(exc, say)
    finally:
        signals.armed = False
        mark('run_ended_s')
        progress({'done': True})
        # Every node at once, the recorder last: stopping together, plant and controller still
        # hear each other while they flush what they wrote (a reader already gone never
        # acknowledges, its writer would wait out its flush timeout).
        for d in drivers.values():
            d.release()
        codes = procs.stop([[n for n in procs.procs if n != 'recorder']])
        mark('stopped_s')
        finals = dict(watch.latest) if watch is not None else {}
        if watch is not None:
            watch.close()
        rclpy.try_shutdown()
    from ewb_runtime.process import TEARDOWN_STALLED_EXIT
    for n, c in codes.items():
        if c == TEARDOWN_STALLED_EXIT:
            # Its outputs were flushed and its files closed: nothing is lost, said and kept.
            say(f"node {n}: the middleware's teardown stalled after its outputs were flushed; "
                f'ended by its SIGALRM (stacks in {procs.log_path(n)})')
    bad = {n: c for n, c in codes.items() if c not in (0, -2, TEARDOWN_STALLED_EXIT)
           and not any(d.expected_death(n) for d in drivers.values()) and n not in lost}
    if bad and not died:
        for n, c in bad.items():
            say(f'node {n} ended abnormally: {describe_exit(c)} (log: {procs.log_path(n)})')
        status = 1
    _write_scenario(sc, out, say)
    if record is not None and bag.is_dir() and 'recorder' not in lost:
        _write_scenario(sc, bag, say)  # a bag that says what ran: ewb-bag metrics' bound
    if (bag / 'metadata.yaml').is_file():
        _write_outputs(sc, bag, out, finals, say, drivers, t_run_wall[0])
    elif 'recorder' in lost and any(bag.glob('*.mcap')):
        # What the recorder completed before it died is on disk: the outputs of that part.
        _write_outputs(sc, bag, out, finals, say, drivers, t_run_wall[0], salvaged=True)
    elif status == 0:
        say(f'no bag was written at {bag} (recorder log: {procs.log_path("recorder")})')
        status = 1
    if lost:
        status = status or 1
        if 'recorder' in lost:
            say(f'the recording is incomplete: the recorder died during the run '
                f'({describe_exit(lost["recorder"])}, log {procs.log_path("recorder")}); the '
                f'outputs hold what it wrote before, `ewb-bag repair {bag}` restores the bag')
        if 'live' in lost:
            say(f'the live view died during the run ({describe_exit(lost["live"])}, log '
                f'{procs.log_path("live")}); the run and its recording went on without it')
    if record is None:
        shutil.rmtree(bag, ignore_errors=True)
    signals.restore()
    mark('outputs_written_s')
    # Where the wall time went (the scenario's overhead): the run itself is
    # run_ended - run_started; everything else is overhead.
    phases['total_wall_s'] = time.monotonic() - t_begin
    phases['overhead_s'] = phases['total_wall_s'] - (
        phases.get('run_ended_s', 0.0) - phases.get('run_started_s', 0.0))
    (out / 'overhead.json').write_text(json.dumps(phases, indent=2) + '\n')
    return status


def _write_scenario(sc: Scenario, where: Path, say: Callable[[str], None]) -> None:
    from ewb_sim.spec import SCENARIO_FILE, spec_to_json
    path = where / SCENARIO_FILE
    try:
        path.write_text(json.dumps({ns: spec_to_json(spec) for ns, spec in sc.specs.items()},
                                   indent=2) + '\n')
    except OSError as exc:
        say(f'could not write {path}: {exc.strerror or exc}')


def _said(watch: Any, node: str, message: str) -> bool:
    st = watch.latest.get(node)
    return st is not None and st.message == message


#: Nodes with no safety role: when one dies the run goes on (it is reported, and the launcher
#: exits non-zero saying what it cost); when a loop node dies the run stops.
NO_SAFETY_ROLE = ('recorder', 'live')


def _check_dead(procs: NodeProcesses, when: str, drivers: dict[str, Any] | None = None,
                lost: dict[str, Any] | None = None, say: Callable[[str], None] | None = None
                ) -> None:
    dead = [(n, c) for n, c in procs.dead()
            if not any(d.expected_death(n) for d in (drivers or {}).values())]
    if lost is not None:
        for n, c in [(n, c) for n, c in dead if n in NO_SAFETY_ROLE]:
            if n not in lost:
                lost[n] = c
                if say is not None:
                    say(f'node {n} died {when}: {describe_exit(c)} (log: {procs.log_path(n)});'
                        ' the run goes on without it')
        dead = [(n, c) for n, c in dead if n not in NO_SAFETY_ROLE]
    if dead:
        raise _Failure('; '.join(
            f'node {n} died {when}: {describe_exit(c)} (log: {procs.log_path(n)})'
            for n, c in dead))


def _writers_reaching(sc: Scenario, watch: Any) -> list[str]:
    """What is still missing for every writer and reader of the run to have matched every peer
    the graph shows: each node reports how many readers each of its writers and how many
    writers each of its readers has matched (``readers:<topic>``, ``writers:<topic>`` in its
    status). Both sides must have matched for a sample to get through; what is sent before
    that is lost beyond the writer's history - the first demands of a lockstep run, for a
    recorder matched one announcement period late."""
    from ewb_runtime.node import READERS_PREFIX, WRITERS_PREFIX
    ours = ('ewb_plant', 'ewb_demand') if sc.external is not None else (
        'ewb_plant', 'ewb_controller', 'ewb_demand')
    nodes = [ifc.topic_in(ns, node) for ns in sc.corners for node in ours]
    nodes.append('/ewb_recorder')
    if _clock_node(sc):
        nodes.append('/ewb_clock')
    if '/ewb_live' in watch.latest:
        nodes.append('/ewb_live')
    missing = []
    for fqn in nodes:
        st = watch.latest.get(fqn)
        if st is None:
            missing.append(f'{fqn}: no status yet')
            continue
        for key, value in st.values.items():
            if key.startswith(READERS_PREFIX):
                topic, side = key[len(READERS_PREFIX):], 'readers'
                want, who = watch.subscribers(topic), watch.subscriber_nodes
            elif key.startswith(WRITERS_PREFIX) and fqn == '/ewb_recorder':
                # The loop's own readers need no check: the loop does not advance without them.
                topic, side = key[len(WRITERS_PREFIX):], 'writers'
                want, who = watch.publishers(topic), watch.publisher_nodes
            else:
                continue
            if int(value) < want:
                peers = ', '.join(sorted(who(topic)))
                missing.append(f'{fqn} matches {value} of the {want} {side} of {topic} '
                               f'({peers}); a peer it cannot match (incompatible QoS) '
                               f'holds the start')
    return missing


def _clock_node(sc: Scenario) -> bool:
    return len(sc.corners) > 1 and sc.mode != 'realtime'


def external_controller(sc: Scenario, ns: str) -> str | None:
    """The external controller's node name in corner ``ns``; None for the first writer."""
    if not sc.external:
        return None
    return sc.external if sc.external.startswith('/') else ifc.topic_in(ns, sc.external)


def _wait_connected(sc: Scenario, watch: Any, procs: NodeProcesses, deadline: float,
                    check: Callable[[], None]) -> None:
    """Until every reader of the run is in the graph - by node, not by count (a stranger's
    reader must not stand in for the recorder) - and every writer has matched every reader
    the graph shows (:func:`_writers_reaching`). An external controller named is waited for by
    name; unnamed, any node that writes the commands and reads the encoder."""
    needs: list[tuple[str, str, set[str]]] = []
    anyone: list[tuple[str, str]] = []          # (topic, pub/sub): any node but the suite's
    rec = '/ewb_recorder'
    for ns in sc.corners:
        t = lambda name, ns=ns: ifc.topic_in(ns, name)  # noqa: E731
        plant, demand = t('ewb_plant'), t('ewb_demand')
        ctrl = t('ewb_controller') if sc.external is None else external_controller(sc, ns)
        needs += [(t(ifc.ENCODER), 'sub', {rec}), (t(ifc.MOTOR_VOLTAGE), 'sub', {plant, rec}),
                  (t(ifc.CLAMP_FORCE_DEMAND), 'pub', {demand}),
                  (t(ifc.CLAMP_FORCE_DEMAND), 'sub', {rec}),
                  (t(ifc.CLAMP_FORCE), 'sub', {rec}), (t(ifc.PAD_MU_ESTIMATE), 'sub', {rec})]
        if ctrl is not None:
            needs += [(t(ifc.ENCODER), 'sub', {ctrl}), (t(ifc.MOTOR_VOLTAGE), 'pub', {ctrl})]
            if sc.external is None:
                needs.append((t(ifc.CLAMP_FORCE_DEMAND), 'sub', {ctrl}))
        else:
            anyone += [(t(ifc.ENCODER), 'sub'), (t(ifc.MOTOR_VOLTAGE), 'pub')]
        if _clock_node(sc):
            needs += [(t(ifc.CORNER_CLOCK), 'sub', {'/ewb_clock'}),
                      (ifc.CLOCK, 'sub', {demand})]
    suite = {rec, '/ewb_live', '/ewb_bringup'}
    while True:
        check()
        _check_dead(procs, 'before the run')
        missing = []
        for topic, kind, nodes in needs:
            have = (watch.subscriber_nodes(topic) if kind == 'sub'
                    else watch.publisher_nodes(topic))
            if not nodes <= have:
                missing.append(f'{", ".join(sorted(nodes - have))} not yet '
                               f'{"reading" if kind == "sub" else "writing"} {topic}')
        for topic, kind in anyone:
            have = (watch.subscriber_nodes(topic) if kind == 'sub'
                    else watch.publisher_nodes(topic))
            if not have - suite:
                verb = 'reading' if kind == 'sub' else 'writing'
                missing.append(f'no external controller {verb} {topic} yet')
        if not missing:
            missing = _writers_reaching(sc, watch)
            if not missing:
                break
        if time.monotonic() > deadline:
            hint = (' (start the controller node; its writer of ewb/motor_voltage must be '
                    'reliable and transient-local, its readers reliable)'
                    if sc.external is not None else '')
            raise _Failure(f'nodes did not connect: {"; ".join(missing[:3])}{hint}')
        watch.poll(0.02)


def _wait_first_answers(sc: Scenario, watch: Any, procs: NodeProcesses, deadline: float,
                        check: Callable[[], None]) -> None:
    """An external controller is connected; until it answers each corner's first encoder
    sample (what an answer is: a command stamped like the sample it answers)."""
    seen = {ns: watch.watch_first(ifc.Vector3Stamped, ifc.topic_in(ns, ifc.MOTOR_VOLTAGE))
            for ns in sc.corners}
    while not all(s() for s in seen.values()):
        check()
        _check_dead(procs, 'before the first answer')
        if time.monotonic() > deadline:
            silent = [ifc.topic_in(ns, ifc.MOTOR_VOLTAGE) for ns, s in seen.items() if not s()]
            who = sc.external or 'the first writer'
            raise _Failure(f'the external controller ({who}) did not answer the first encoder '
                           f'sample: nothing on {", ".join(silent)} (an answer is a '
                           'Vector3Stamped stamped like the sample it answers)')
        watch.poll(0.02)


def _write_outputs(sc: Scenario, bag: Path, out: Path, finals: dict[str, Any],
                   say: Callable[[str], None], drivers: dict[str, Any] | None = None,
                   t_run_wall: float = math.nan, salvaged: bool = False) -> None:
    plot = sc.plot
    from rclpy.serialization import deserialize_message
    from ewb_recorder.bag import read_raw, read_raw_salvaged
    from ewb_sim.io import write_metrics_json, write_trace_csv
    from ewb_sim.bound import bound_for_spec
    from ewb_sim.metrics import compute_metrics
    from ewb_sim.summary import format_summary, scenario_line
    from ewb_sim.trace import TraceAssembler
    # Rows go to a spool file per corner, not to memory: a run of any length.
    asm = TraceAssembler(spool_dir=out)
    recorded: dict[str, dict[str, str]] = {}     # every node's last status in the bag
    first_errors: dict[str, tuple[int, str]] = {}  # (log time ns, message) of each node
    # File order: the assembler waits WINDOW periods for a row, far more than a take batch.
    messages = read_raw_salvaged(bag) if salvaged else read_raw(bag, log_time_order=False)
    for topic, log_ns, data in messages:
        if topic == ifc.DIAGNOSTICS:
            for st in deserialize_message(data, ifc.DiagnosticArray).status:
                recorded[st.name] = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) \
                    else int(st.level)
                if level >= 2 and (st.name not in first_errors
                                   or log_ns < first_errors[st.name][0]):
                    first_errors[st.name] = (int(log_ns), st.message)
        else:
            asm.add(topic, data)
    traces: dict[str, Any] = {}
    steps = {ns: sc.specs[ns].scenario().steps for ns in sc.corners}
    metrics_all, timing_all = {}, {}
    several = len(sc.corners) > 1
    for ns in sc.corners:
        trace = asm.traces(steps[ns]).get(ns)
        if salvaged and trace is not None:
            trace = _complete_rows(trace)
        plant = finals.get(ifc.topic_in(ns, 'ewb_plant'))
        timing: dict[str, Any] = {'periods': 0, 'missing_commands': 0}
        if plant is not None:
            timing.update({k: int(plant.values[k]) for k in TIMING_KEYS_INT
                           if k in plant.values})
            timing.update({k: float(plant.values[k]) for k in TIMING_KEYS_FLOAT
                           if k in plant.values and plant.values[k] != 'nan'})
        if trace is None or not len(trace.t):
            say(f'{ns or "corner"}: no complete control period in the bag')
            continue
        if len(trace.t) < steps[ns]:
            say(f'{ns or "corner"}: the trace holds {len(trace.t)} of the run\'s {steps[ns]} '
                f'periods (to {trace.t[-1]:.3f} s): metrics of that part')
        traces[ns] = trace
        spec = sc.specs[ns]
        # The same metrics as ewb-sim run's, the settling bound included.
        metrics = compute_metrics(trace, bound_for_spec(spec))
        n = len(trace.t)
        answered = int(sum(math.isfinite(v) for v in trace.voltage_V))
        timing.update(periods=n, missing_commands=n - answered)
        if timing.get('steps'):
            timing['late_share'] = timing.get('late', 0) / timing['steps']
        suffix = f'_{ns}' if several else ''
        write_trace_csv(out / f'trace{suffix}.csv', trace)
        metrics_all[ns] = metrics
        timing_all[ns] = timing
        print(f'{ns + ": " if ns else ""}{sc.mode} over DDS, {n} periods, '
              f'{timing["missing_commands"]} without a command'
              + (f', {100 * timing["late_share"]:.2f} % of the periods late'
                 if sc.mode == 'realtime' and 'late_share' in timing else ''))
        print(format_summary(metrics, spec, trace))
        if plot:
            from ewb_sim.plots import plot_run
            name = f'plot{suffix}.png'
            plot_run(trace, out / name, scenario_line(spec), metrics)
            print(f'plot: {out / name}')
    if several:
        write_metrics_json(out / 'metrics.json', metrics_all)
        (out / 'timing.json').write_text(json.dumps(timing_all, indent=2) + '\n')
    elif metrics_all:
        write_metrics_json(out / 'metrics.json', metrics_all[sc.corners[0]])
        (out / 'timing.json').write_text(json.dumps(timing_all[sc.corners[0]], indent=2) + '\n')
    if metrics_all:
        print(f'metrics: {out / "metrics.json"}')
    if sc.faults:
        _write_fault_figures(sc, out, traces, recorded, drivers or {}, first_errors,
                             t_run_wall)
    sys.stdout.flush()
    for spool in out.glob('.trace_*.f64'):
        spool.unlink()


def _complete_rows(trace: Any) -> Any:
    """A recording cut off mid-period leaves its last rows partly recorded (the topics of one
    period are written one after the other): the trace up to its last complete row."""
    import numpy as np
    from ewb_sim.metrics import Trace
    plant = np.all(np.isfinite(np.column_stack([trace.clamp_force_N, trace.voltage_V,
                                                 trace.current_A, trace.mu_true,
                                                 trace.energy_J])), axis=1)
    n = int(np.argmin(plant)) if not plant.all() else len(plant)
    # The controller's topics of the last periods may be missing too (an estimate is NaN
    # mid-run only where a sample was declined, never in a cut-off tail's last rows alone).
    while n and not (np.isfinite(trace.mu_hat[n - 1]) and np.isfinite(trace.demand_N[n - 1])):
        n -= 1
    return Trace(**{f: (getattr(trace, f)[:n] if isinstance(getattr(trace, f), np.ndarray)
                        else getattr(trace, f))
                    for f in ('t', 'demand_N', 'clamp_force_N', 'voltage_V', 'motor_angle_rad',
                              'motor_rate_rad_s', 'current_A', 'mu_true', 'mu_hat', 'energy_J',
                              'diverged')})


def _write_fault_figures(sc: Scenario, out: Path, traces: dict[str, Any],
                         recorded: dict[str, dict[str, str]], drivers: dict[str, Any],
                         first_errors: dict[str, tuple[int, str]], t_run_wall: float) -> None:
    """faults.json from every node's last recorded status, as the offline run writes it."""
    from ewb_sim.faultfig import ROLES, fault_figures, write_fault_figures
    from ewb_runtime.reporter import ONSET_PREFIX
    several = len(sc.corners) > 1
    onsets: dict[str, float] = {}
    counts: dict[str, dict[str, int]] = {}
    killed: list[str] = []
    for ns in sc.corners:
        prefix = f'{ns}/' if several else ''
        for role in ROLES:
            values = recorded.get(ifc.topic_in(ns, f'ewb_{role}'))
            if values is None:
                continue
            for key, value in values.items():
                if key.startswith(ONSET_PREFIX):
                    onsets[f'{prefix}{role}:{key[len(ONSET_PREFIX):]}'] = float(value)
            counts[f'{prefix}{role}'] = {k: int(float(v)) for k, v in values.items()
                                         if v.lstrip('-').replace('.', '', 1).isdigit()}
        d = drivers.get(ns)
        if d is not None:
            killed += [f'{prefix}{n}' for n in sorted(d.dead)]
    spec = sc.specs[sc.corners[0]]
    figures = fault_figures(spec.faults, spec.fault_seed, traces, onsets, counts, killed)
    # What only the wall clock can tell (a realtime run): when the launcher acted, and when each
    # node's first ERROR was recorded, both from the plants' start.
    actions = sorted((t, f'{ns + "/" if ns else ""}{what}') for ns, d in drivers.items()
                     for t, what in d.log)
    if sc.mode == 'realtime' and math.isfinite(t_run_wall):
        t0 = t_run_wall
        figures['wall'] = {
            'actions_s': [[round(t - t0, 6), what] for t, what in actions],
            'first_errors_s': {name: [round(ns * 1e-9 - t0, 6), message]
                               for name, (ns, message) in sorted(first_errors.items())}}
    write_fault_figures(out / 'faults.json', figures)
