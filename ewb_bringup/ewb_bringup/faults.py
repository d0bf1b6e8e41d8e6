"""The launcher's side of a fault schedule: what the nodes cannot do to themselves.

The nodes apply their own port faults (:mod:`ewb_runtime.faults`, by their own time); this part
executes the rest - a process killed or stopped, a foreign writer - and tells the nodes that
wait for a peer what no longer comes.

Lockstep: every such fault happens at an exact simulated instant. Each node that has to stand
still for it gets that instant as a hold point (``lockstep_holds_s``); once the node reports it
is held there, the actions of that instant run in order - signal the process and wait until it
is dead or stopped, change the waiting nodes' ``lockstep_awaits``, send a foreign writer's
window and wait until its target has refused it - and the node is resumed. Which node holds:

=================================== ======================================================
fault                                held, and what happens there
=================================== ======================================================
``kill:controller@T``                the plant at T: the controller is killed, the plant no
                                     longer waits for commands
``stop:controller@T+D``              the plant at T (stopped, the plant steps on) and at T+D
                                     (continued, the plant waits again; the controller
                                     answers its backlog, which the plant takes as late)
``kill:plant@T``                     the plant at T: it is killed, the controller's time
                                     follows ``/clock``, which this launcher then publishes
``kill:demand@T``, ``stop:demand``   the player at T (it has sent everything before T); the
                                     controller no longer waits for demands (until T+D,
                                     when the plant holds and the player is continued)
``drop``/``stale-stamp`` of a link   the plant at T and T+D: the controller stops and starts
                                     waiting for that input (the encoder: its time follows
                                     ``/clock`` meanwhile)
``rogue-voltage``, ``rogue-demand``, the plant at T: the window's samples are sent at once,
``rogue-encoder``                    the run goes on once the target reported them
``stop:plant``                       nothing: simulated time does not pass while the plant
                                     is stopped, so no node can tell
=================================== ======================================================

Realtime: the same faults at wall-clock instants after the run started (the benchmark).
"""

from __future__ import annotations

import dataclasses
from functools import partial
import signal
import time
from typing import Any, Callable

from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.faults import FOREIGN_KINDS, Fault, format_faults, for_corner
from ewb_runtime.pacer import ALL

__all__ = ['FaultDriver', 'node_faults', 'lockstep_holds']

#: How long the launcher waits for a node to report what a fault made it do, s.
REPORT_WAIT_S = 20.0
#: The /clock step the launcher publishes once it has taken over from a killed plant, s.
CLOCK_STEP_S = 0.005


def _node(corner: str, name: str) -> str:
    return ifc.topic_in(corner, name)


def node_faults(faults: list[Fault], corner: str) -> dict[str, str]:
    """The ``faults`` parameter of each node of ``corner``: what it applies itself."""
    mine = for_corner(faults, corner)
    plant = [f for f in mine if f.kind in ('nan-encoder', 'clock-jump') or
             (f.target in ('encoder', 'command') and f.kind in ('drop', 'loss', 'stale-stamp',
                                                                 'bad-stamp'))]
    controller = [f for f in mine if f.kind == 'lie']
    demand = [f for f in mine if f.target == 'demand' and
              f.kind in ('drop', 'loss', 'stale-stamp', 'bad-stamp', 'bad-demand')]
    return {'plant': format_faults(plant), 'controller': format_faults(controller),
            'demand': format_faults(demand)}


@dataclasses.dataclass
class _Action:
    at_ns: int
    node: str                  #: which node holds: 'plant' or 'demand'
    run: Callable[[], None]
    what: str


def lockstep_holds(actions: list[_Action], node: str) -> str:
    return ','.join(repr(t * 1e-9) for t in sorted({a.at_ns for a in actions
                                                    if a.node == node}))


class FaultDriver:
    """Executes one corner's launcher faults (see the module docstring).

    Parameters
    ----------
    faults : list of Fault
        The run's schedule.
    corner : str
        The corner ('' without namespaces).
    mode : str
        lockstep or realtime.
    procs : object
        The launcher's node processes (``pid(name)``, ``wait(name)``).
    watch : object
        The launcher's ROS side (statuses, parameters, services, publishers).
    tag : str
        The corner's process name prefix (``fl_``).
    period_s, duration_s : float
        The control period and the run's length.
    say : callable
        One line for the user.
    """

    def __init__(self, faults: list[Fault], corner: str, mode: str, procs: Any, watch: Any,
                 tag: str, period_s: float, duration_s: float,
                 say: Callable[[str], None]) -> None:
        self.faults = for_corner(faults, corner)
        self.corner = corner
        self.mode = mode
        self.procs = procs
        self.watch = watch
        self.tag = tag
        self.period_ns = int(round(period_s * 1e9))
        self.duration_ns = int(round(duration_s * 1e9))
        self.say = say
        self.fqn = {n: _node(corner, f'ewb_{n}') for n in ('plant', 'controller', 'demand')}
        self.dead: set[str] = set()
        #: Nodes stopped now (never asked anything: a stopped process answers no service).
        self.frozen: set[str] = set()
        #: Hold points already acted on, (node, at_ns): a status may still say held after
        #: the resume.
        self._resumed: set[tuple[str, int]] = set()
        self.clock_from_ns: int | None = None
        self.clock_done = False
        self.log: list[tuple[float, str]] = []
        self._pubs: dict[str, Any] = {}
        self._controller_awaits = {'encoder', 'demand'}
        self.actions = self._plan()
        self._done: set[int] = set()
        self._t_run: float | None = None
        self._clock_ns = 0

    # -- the plan -------------------------------------------------------------------------------
    def _plan(self) -> list[_Action]:
        out: list[_Action] = []
        for f in self.faults:
            end = f.end_ns
            if f.kind == 'kill' and f.target == 'controller':
                out.append(_Action(f.start_ns, 'plant', lambda: self._kill('controller',
                                                                           awaits=('plant', '')),
                                   str(f)))
            elif f.kind == 'stop' and f.target == 'controller' and end is not None:
                out.append(_Action(f.start_ns, 'plant',
                                   lambda: self._stop('controller', ('plant', '')), str(f)))
                out.append(_Action(end, 'plant',
                                   lambda: self._cont('controller', ('plant', ALL)), str(f)))
            elif f.kind == 'kill' and f.target == 'plant':
                out.append(_Action(f.start_ns, 'plant', partial(self._kill_plant, f.start_ns),
                                   str(f)))
            elif f.kind in ('kill', 'stop') and f.target == 'demand':
                stop = f.kind == 'stop'
                out.append(_Action(f.start_ns, 'demand',
                                   partial(self._player_gone, stop), str(f)))
                if stop and end is not None:
                    out.append(_Action(end, 'plant', self._player_back, str(f)))
            elif f.kind in ('drop', 'stale-stamp') and f.target in ('encoder', 'demand'):
                link = f.target
                out.append(_Action(f.start_ns, 'plant',
                                   partial(self._await, link, False), str(f)))
                if end is not None:
                    out.append(_Action(end, 'plant',
                                       partial(self._await, link, True), str(f)))
            elif f.kind in FOREIGN_KINDS:
                out.append(_Action(f.start_ns, 'plant', partial(self._rogue, f), str(f)))
        return sorted(out, key=lambda a: a.at_ns)

    def holds(self, node: str) -> str:
        """The ``lockstep_holds_s`` parameter of the corner's ``node`` (lockstep)."""
        return lockstep_holds(self.actions, node) if self.mode == 'lockstep' else ''

    def prepare(self) -> None:
        """Before the run: the foreign writers' publishers exist, so that discovery is done
        when their window comes."""
        for f in self.faults:
            if f.kind == 'rogue-voltage':
                self._publisher(ifc.MOTOR_VOLTAGE, ifc.Vector3Stamped)
            elif f.kind == 'rogue-demand':
                self._publisher(ifc.CLAMP_FORCE_DEMAND, ifc.WrenchStamped)
            elif f.kind == 'rogue-encoder':
                self._publisher(ifc.ENCODER, ifc.JointState)
            elif f.kind == 'kill' and f.target == 'plant':
                self._publisher(ifc.CLOCK, ifc.Clock)

    def _publisher(self, topic: str, kind: Any) -> Any:
        pub = self._pubs.get(topic)
        if pub is None:
            resolved = ifc.topic_in(self.corner, topic)
            qos = ifc.CLOCK_PUBLISH_QOS if topic == ifc.CLOCK else (
                ifc.demand_qos(self.mode == 'lockstep') if topic == ifc.CLAMP_FORCE_DEMAND
                else ifc.control_qos(self.mode == 'lockstep'))
            pub = self._pubs[topic] = self.watch.node.create_publisher(kind, resolved, qos)
        return pub

    # -- actions --------------------------------------------------------------------------------
    def _name(self, node: str) -> str:
        return f'{self.tag}{node}'

    def _note(self, what: str, at: float | None = None) -> None:
        self.log.append((time.time() if at is None else at, what))

    def _kill(self, node: str, awaits: tuple[str, str] | None = None) -> None:
        at = time.time()
        self.procs.signal(self._name(node), signal.SIGKILL)
        self.procs.wait(self._name(node), 10.0)
        self.dead.add(node)
        self._note(f'{node} killed', at)
        if awaits is not None:
            self._set_awaits(*awaits)

    def _stop(self, node: str, awaits: tuple[str, str]) -> None:
        name = self._name(node)
        at = time.time()
        self.procs.signal(name, signal.SIGSTOP)
        self.procs.wait_stopped(name, 10.0)
        self.frozen.add(node)
        self._note(f'{node} stopped', at)
        self._set_awaits(*awaits)

    def _cont(self, node: str, awaits: tuple[str, str] | None = None) -> None:
        self.procs.signal(self._name(node), signal.SIGCONT)
        self.frozen.discard(node)
        self._note(f'{node} continued')
        if awaits is not None:
            self._set_awaits(*awaits)

    def _set_awaits(self, node: str, awaits: str) -> None:
        if node in self.dead or node in self.frozen or self.mode != 'lockstep':
            return
        if self._name(node) not in self.procs.procs:
            return        # an external controller: what it waits for is its own affair
        self.watch.set_parameters(self.fqn[node], {'lockstep_awaits': awaits})

    def _await(self, link: str, on: bool) -> None:
        """The controller (un)waits for ``link`` (its time follows /clock while the encoder
        is not awaited)."""
        (self._controller_awaits.add if on else self._controller_awaits.discard)(link)
        self._set_awaits('controller', ','.join(sorted(self._controller_awaits)))

    def _player_gone(self, stopped: bool) -> None:
        if stopped:
            self._stop('demand', ('controller', ''))
        else:
            self._kill('demand')
        self._await('demand', False)

    def _player_back(self) -> None:
        self._cont('demand')
        # The player was held at its hold point when it was stopped: let it go on.
        self._resume('demand')
        self._await('demand', True)

    def _kill_plant(self, t_ns: int) -> None:
        self._kill('plant')
        self._await('encoder', False)
        self.clock_from_ns = t_ns

    def _rogue(self, f: Fault) -> None:
        """A foreign writer's whole window, then wait until its target refused it."""
        end = f.end_ns if f.end_ns is not None else f.start_ns + self.period_ns
        if f.kind == 'rogue-voltage':
            name = self.fqn['controller'] if f.spoof else _node(self.corner, 'ewb_rogue')
            pub, write = self._publisher(ifc.MOTOR_VOLTAGE, ifc.Vector3Stamped), \
                cdr.Vector3Writer(name)
            for stamp in range(f.start_ns, end, self.period_ns):
                pub.publish(write(stamp, f.value))
            target, key = 'plant', 'foreign'
        elif f.kind == 'rogue-encoder':
            name = self.fqn['plant'] if f.spoof else _node(self.corner, 'ewb_rogue')
            pub, encoder = self._publisher(ifc.ENCODER, ifc.JointState), cdr.EncoderWriter(name)
            for stamp in range(f.start_ns, end, self.period_ns):
                pub.publish(encoder(stamp, f.value, 0.0))
            target, key = 'controller', 'foreign_encoder'
        else:
            name = self.fqn['demand'] if f.spoof else _node(self.corner, 'ewb_rogue')
            pub, wrench = self._publisher(ifc.CLAMP_FORCE_DEMAND, ifc.WrenchStamped), \
                cdr.WrenchWriter(name)
            for stamp in range(f.start_ns, end, self.period_ns):
                pub.publish(wrench(stamp, f.value))
            target, key = 'controller', 'foreign_demand'
        self._note(f'{f}: {len(range(f.start_ns, end, self.period_ns))} samples sent')
        if self.mode == 'lockstep':
            self._wait_for(target, f'onset_s:{key}', f'{f}: {self.fqn[target]} never '
                           'reported the foreign writer')

    def _wait_for(self, node: str, value: str, failure: str) -> None:
        deadline = time.monotonic() + REPORT_WAIT_S
        fqn = self.fqn[node]
        while time.monotonic() < deadline:
            st = self.watch.latest.get(fqn)
            if st is not None and value in st.values:
                return
            self.watch.poll(0.01)
        raise RuntimeError(failure)

    def _resume(self, node: str) -> None:
        self.watch.trigger(self.fqn[node], 'resume')

    # -- the launcher's loop --------------------------------------------------------------------
    def poll(self) -> None:
        """Called from the launcher's loop: lockstep, the held nodes' actions; realtime, the
        actions whose wall-clock time has come."""
        if self.mode == 'lockstep':
            for node in ('plant', 'demand'):
                if node in self.dead:
                    continue
                st = self.watch.latest.get(self.fqn[node])
                held = st.values.get('held_at_s') if st is not None else None
                if held is None:
                    continue
                at_ns = int(round(float(held) * 1e9))
                if (node, at_ns) in self._resumed:
                    continue
                self._resumed.add((node, at_ns))
                for i, a in enumerate(self.actions):
                    if a.node == node and a.at_ns == at_ns and i not in self._done:
                        self._done.add(i)
                        a.run()
                if node not in self.dead and node not in self.frozen:
                    self._resume(node)
            self._drive_clock()
        else:
            if self._t_run is None:
                self._t_run = time.monotonic()
            now_ns = int((time.monotonic() - self._t_run) * 1e9)
            for i, a in enumerate(self.actions):
                if i not in self._done and a.at_ns <= now_ns:
                    self._done.add(i)
                    a.run()

    def _drive_clock(self) -> None:
        """After the plant's death the launcher publishes /clock, a step at a time, to the end
        of the run; the corner is done once the controller's time got there."""
        if self.clock_from_ns is None or self.clock_done:
            return
        pub = self._pubs[ifc.CLOCK]
        step = int(round(CLOCK_STEP_S * 1e9))
        t = self._clock_ns = min(max(self._clock_ns, self.clock_from_ns) + step,
                                 self.duration_ns)
        pub.publish(cdr.encode_clock(t))
        if t >= self.duration_ns:
            st = self.watch.latest.get(self.fqn['controller'])
            if st is not None and float(st.values.get('sim_time_s', -1)) * 1e9 >= \
                    self.duration_ns - self.period_ns:
                self.clock_done = True

    def release(self) -> None:
        """Before the launcher stops the nodes: a node still stopped is continued (a stopped
        process cannot stop in order)."""
        for node in list(self.frozen):
            self._cont(node)

    def finished(self) -> bool:
        """Whether the corner's run is over although its plant cannot say so (it was killed):
        lockstep, once the controller's time got to the end; realtime, once the run's length
        has passed."""
        if 'plant' not in self.dead:
            return False
        if self.mode == 'lockstep':
            return self.clock_done
        return self._t_run is not None and \
            time.monotonic() - self._t_run >= self.duration_ns * 1e-9

    def expected_death(self, name: str) -> bool:
        return name in (self._name(n) for n in self.dead)
