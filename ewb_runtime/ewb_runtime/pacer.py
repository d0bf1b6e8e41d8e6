"""The pacer: the one part of a node that knows whether it runs in lockstep or in real time.

As ros2_control's scheduler calls ``update(time, period)`` and a controller never learns the
mode, a node here hands its work to a pacer and stays out of time: the pacer owns the take
loop, the time base its supervision runs on (:mod:`ewb_runtime.timebase`), when each period is
done, and the scheduling settings. Three shapes of work, each with a lockstep and a realtime
form:

* a **source** (the plant): publishes a period's samples, takes the answers, steps;
* a **responder** (the controller): answers each sample of its input stream;
* a **follower** (the demand player): publishes on a time grid.

Lockstep
--------
Deterministic: a source steps once every answer it awaits for the period is in (the answer of
the bound writer, or its decline); a responder acts on a sample once the inputs it awaits have
reached the sample's time; a follower stays ``lookahead_s`` ahead of ``/clock``. What a node
awaits is its ``lockstep_awaits`` parameter (``*``: all it has); a harness that kills a peer
tells the nodes that wait for it what no longer comes (``ewb_bringup``). At a hold point
(``lockstep_holds_s``) the node stops before that period's work, reports ``held_at_s`` in its
status and waits until its ``~/resume`` service is called: the harness injects a fault at that
simulated instant, exactly. A wait longer than ``lockstep_timeout_s`` of wall time is a WARN and
the period goes on without what it waited for (a node run by hand, whose peer died unseen).

Realtime
--------
The source steps on a wall-clock schedule, taking the newest command; the responder answers the
newest sample; the follower publishes every period. Timeouts run on the loop's clock without
the process' own stalls (:mod:`ewb_runtime.run_clock`).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable, Protocol, Sequence

from std_srvs.srv import Trigger

from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.config import ALL, CommonConfig, PacerConfig, holds_ns
from ewb_runtime.process import running
from ewb_runtime.reporter import StatusReporter
from ewb_runtime.status import Level
from ewb_runtime.take_loop import Handler, TakeLoop
from ewb_runtime.timebase import (ClockFollower, RunTime, SimTime)

__all__ = ['PacerConfig', 'Pacer', 'LockstepPacer', 'RealtimePacer', 'make_pacer', 'Source',
           'Responder', 'Follower', 'RESUME_SERVICE', 'ALL']

RESUME_SERVICE = '~/resume'
#: Realtime: a source this many periods behind the wall clock lives them all; further behind,
#: the gap is skipped and reported.
MAX_CATCH_UP = 200
#: Realtime: a boundary this late is reported with where the time went.
OVERRUN_REPORT_S = 0.005
#: Realtime: the least a follower sleeps between two periods, s (under SCHED_FIFO it must
#: never run busy; it bounds a follower to ~2 kHz).
MIN_IDLE_S = 0.0005


class Source(Protocol):
    def publish_period(self, t_ns: int, wire_ns: int) -> Iterable[Any]:
        """Publish the samples of the period at ``t_ns`` (wire stamp of a normal sample
        ``wire_ns``); returns the keys of the answers the period awaits (the wire stamps, or
        a source's own keys: :meth:`LockstepPacer.run_source`)."""
        ...

    def step(self, now_s: float) -> None:
        ...

    def finished(self) -> bool:
        ...


class Responder(Protocol):
    """What a responder's pacer asks of its core (the items it acts on have ``stamp_ns``,
    ``end_of_run`` and ``timed``: False for a sample whose stamp was refused, which marks no
    time and so waits for no input)."""

    def missing(self, stamp_ns: int) -> list[str]:
        """Inputs that have not reached ``stamp_ns`` yet."""
        ...

    def tick(self) -> None:
        """Time passes (the time base's now): timeouts."""
        ...

    def next_deadline_s(self) -> float | None:
        """When a timeout would be due (None: nothing to time out on)."""
        ...


class Follower(Protocol):
    def publish_period(self, t_ns: int, wire_ns: int) -> None:
        ...


class Pacer:
    """What both modes share; see the module docstring."""

    realtime = False

    def __init__(self, node: Any, status: StatusReporter, cfg: PacerConfig,
                 common: CommonConfig, default_awaits: Sequence[str] = ()) -> None:
        self.node = node
        self.status = status
        self.cfg = cfg
        self.common = common
        self.loop = TakeLoop(node)
        self.period_s = cfg.period_s
        self.period_ns = int(round(self.period_s * 1e9))
        self.default_awaits = tuple(default_awaits)
        self._awaits = self._parse_awaits(cfg.lockstep_awaits)
        self.time: Any = None

    @property
    def control_qos(self) -> Any:
        """The control topics' QoS in this mode (lockstep: deep; realtime: 0.2 s)."""
        return ifc.control_qos(not self.realtime)

    @property
    def demand_qos(self) -> Any:
        return ifc.demand_qos(not self.realtime)

    def _parse_awaits(self, text: str) -> set[str]:
        if text.strip() == ALL:
            return set(self.default_awaits)
        return {a.strip() for a in text.split(',') if a.strip()}

    def set_awaits(self, text: str) -> None:
        self._awaits = self._parse_awaits(text)
        self.loop.wake()

    def set_holds(self, text: str) -> None:
        """New hold points (the node's parameter changed)."""

    def apply_parameters(self, changed: dict[str, Any]) -> None:
        """The pacer's own parameters among a node's just-changed ones."""
        if 'lockstep_awaits' in changed:
            self.set_awaits(changed['lockstep_awaits'])
        if 'lockstep_holds_s' in changed:
            self.set_holds(changed['lockstep_holds_s'])

    def awaits(self, name: str) -> bool:
        return name in self._awaits

    def subscribe(self, msg_type: Any, topic: str, qos: Any, handler: Handler) -> Any:
        return self.loop.subscribe(msg_type, topic, qos, handler)

    def enter_loop(self) -> None:
        """For the loop thread once start-up is done: SCHED_FIFO in realtime, the CPU latency
        request and the quiet collector in either mode."""
        from ewb_runtime.node import enter_loop
        enter_loop(self.node, self.common, self.realtime)

    def values(self) -> dict[str, Any]:
        clock = self.loop.clock
        out: dict[str, Any] = {'mode': self.cfg.mode, 'own_stalls': clock.stalls}
        if clock.stalls:
            out['own_stall_max_ms'] = round(clock.longest_s * 1e3, 3)
        return out

    def publish_clock(self, t_ns: int) -> None:
        """Simulated time for sim-time readers (lockstep; nothing in realtime)."""

    def spin(self, timeout_s: float) -> None:
        self.loop.spin_once(timeout_s)

    # -- the three loops, one per role (each mode's pacer has them) ----------------------------
    def run_source(self, src: Source, await_name: str = 'command',
                   name_of: Callable[[Any], str] | None = None) -> None:
        raise NotImplementedError

    def answered(self, key: Any) -> None:
        raise NotImplementedError

    def run_responder(self, resp: Responder, inbox: list[Any],
                      process: Callable[[Any, Callable[[int], None]], None],
                      clock: bool = True) -> None:
        raise NotImplementedError

    def run_follower(self, fol: Follower, lookahead_s: float, max_catch_up_s: float,
                     on_jump: Callable[[str, int], None], clock_qos: Any = None) -> None:
        raise NotImplementedError


class LockstepPacer(Pacer):
    """Simulated time (see the module docstring)."""

    def __init__(self, node: Any, status: StatusReporter, cfg: PacerConfig,
                 common: CommonConfig, default_awaits: Sequence[str] = (),
                 clock_topic: str | None = None) -> None:
        super().__init__(node, status, cfg, common, default_awaits)
        self.time = SimTime(self.period_s)
        self._holds = holds_ns(cfg.lockstep_holds_s)
        self.held_at_ns: int | None = None
        self._resumed = False
        node.create_service(Trigger, RESUME_SERVICE, self._on_resume)
        # Through the status: each reader match publishes it at once - a launcher waits for
        # this writer to reach every reader, and the 1 s status timer alone cost a run ~0.9 s.
        self.clock_pub = (status.publisher(ifc.Clock, clock_topic, ifc.CLOCK_PUBLISH_QOS)
                          if clock_topic else None)
        self._clock_ns = -1
        self._clock_new = False
        self._last_clock_said = 0.0

    def set_holds(self, text: str) -> None:
        self._holds = holds_ns(text)
        self.loop.wake()

    def values(self) -> dict[str, Any]:
        out = super().values()
        out['sim_time_s'] = self.time.now()
        if self.held_at_ns is not None:
            out['held_at_s'] = self.held_at_ns * 1e-9
        return out

    def _on_resume(self, request: Any, response: Any) -> Any:
        response.success = self.held_at_ns is not None
        response.message = ('resumed' if response.success else 'not held')
        self._resumed = True
        self.loop.wake()
        return response

    def hold_if_due(self, t_ns: int) -> bool:
        """Before the work of the period at ``t_ns``: hold at a hold point until resumed.
        False if the node is stopping."""
        while self._holds and self._holds[0] <= t_ns:
            hold = self._holds.pop(0)
            self.held_at_ns = hold
            self._resumed = False
            self.status.info(f'held at {hold * 1e-9:.6f} s (lockstep hold point): waiting for '
                             f'{RESUME_SERVICE}', publish=False)
            self.status.publish()
            while not self._resumed:
                if not running():
                    return False
                self.spin(0.05)
            self.held_at_ns = None
            self.status.request()
        return running()

    def publish_clock(self, t_ns: int) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(cdr.encode_clock(t_ns))
            self._clock_said = t_ns

    def _wait(self, done: Callable[[], bool], what: str, t_ns: int, patient: bool) -> bool:
        """Spin until ``done()``; True if it came. A wait longer than the lockstep timeout (the
        short one, a period, once a wait has missed) goes on without it."""
        limit = self.cfg.lockstep_timeout_s if patient else self.period_s
        start = time.monotonic()
        last_said = start
        while not done():
            if not running():
                return False
            now = time.monotonic()
            if now - start >= limit:
                if patient:
                    self.status.event('lockstep', Level.WARN,
                                      f'no {what} for the period at {t_ns * 1e-9:.3f} s within '
                                      f'{limit:g} s: going on without it',
                                      at_s=self.time.now())
                return False
            if self.clock_pub is not None and now - last_said > 0.05:
                # /clock readers are best effort: say the time again while waiting.
                self.clock_pub.publish(cdr.encode_clock(getattr(self, '_clock_said', 0)))
                last_said = now
            self.spin(min(0.05, limit - (now - start)))
        return True

    # -- a source -------------------------------------------------------------------------------
    def run_source(self, src: Source, await_name: str = 'command',
                   name_of: Callable[[Any], str] | None = None) -> None:
        """Publish, wait for every awaited answer, step, period after period. The keys
        ``publish_period`` returns are the answers' stamps, all of input ``await_name``; a
        source of several streams returns keys of its own and ``name_of(key)`` names each
        one's input (the vehicle: one per corner)."""
        self.enter_loop()
        self.awaiting: set[Any] = set()
        input_of = name_of or (lambda _key: await_name)

        def pending() -> bool:
            return any(self.awaits(input_of(key)) for key in self.awaiting)
        in_sync = True
        k = 0
        self.time.advance(0.0)
        if not self.hold_if_due(0):
            return
        self.awaiting = set(src.publish_period(0, 0))
        while running() and not src.finished():
            t_ns = k * self.period_ns
            got = self._wait(lambda: not pending(), 'answer', t_ns, in_sync)
            if not running():
                return
            if pending():
                self.status.count('late')
            in_sync = got or not pending()
            src.step(self.time.now())
            k += 1
            t_ns = k * self.period_ns
            self.time.advance(self.time.grid_time(t_ns))
            if not self.hold_if_due(t_ns):
                return
            self.awaiting = set(src.publish_period(t_ns, t_ns))
        if running():
            # The last sample is answered too before the run is over (as offline): whether its
            # answer comes before the peers are stopped is then no race.
            self._wait(lambda: not pending(), 'answer', k * self.period_ns, in_sync)

    def answered(self, key: Any) -> None:
        """The bound writer answered (or declined) the sample of ``key`` (its stamp, or the
        source's own key)."""
        self.awaiting.discard(key)

    # -- a responder ----------------------------------------------------------------------------
    def run_responder(self, resp: Responder, inbox: list[Any],
                      process: Callable[[Any, Callable[[int], None]], None],
                      clock: bool = True) -> None:
        """Act on ``inbox`` (filled by the node's handlers, in arrival order) in order, each item
        once the inputs it awaits have reached its stamp (``process(item, advance)``). While
        the encoder is not awaited (its plant was killed, its link is down) the time follows
        ``/clock``."""
        if clock:
            self.loop.subscribe(ifc.Clock, ifc.CLOCK, ifc.CLOCK_QOS, self._on_clock)
        self.enter_loop()
        self._ticked_ns = -self.period_ns
        patient = True

        def advance(stamp_ns: int) -> None:
            while self._ticked_ns + self.period_ns <= stamp_ns:
                self._ticked_ns += self.period_ns
                self.time.advance(self.time.grid_time(self._ticked_ns))
                resp.tick()

        def ready(stamp_ns: int) -> bool:
            return not [m for m in resp.missing(stamp_ns) if self.awaits(m)]

        while running():
            self.spin(0.1 if not inbox else 0.02)
            while inbox and running():
                item = inbox[0]
                if item.end_of_run or not item.timed or ready(item.stamp_ns):
                    inbox.pop(0)
                    process(item, advance)
                    patient = True
                    continue
                if not self._wait(lambda: ready(item.stamp_ns), 'input', item.stamp_ns,
                                  patient):
                    patient = False
                    inbox.pop(0)
                    process(item, advance)
            if not self.awaits('encoder'):
                # Simulated time from /clock, a period at a time as the inputs reach it.
                target = (self._clock_ns // self.period_ns) * self.period_ns
                nxt = self._ticked_ns + self.period_ns
                while nxt <= target and ready(nxt) and running():
                    advance(nxt)
                    nxt += self.period_ns

    def _on_clock(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns = cdr.decode_clock(data)
        except ValueError:
            return
        if t_ns > self._clock_ns:
            self._clock_ns = t_ns
            self._clock_new = True

    # -- a follower -----------------------------------------------------------------------------
    def run_follower(self, fol: Follower, lookahead_s: float, max_catch_up_s: float,
                     on_jump: Callable[[str, int], None], clock_qos: Any = None) -> None:
        """Publish every period up to ``/clock + lookahead``; a jump ahead of more than
        ``max_catch_up_s`` skips the gap (``on_jump('ahead', skipped)``), a jump back plays on
        from the new time (``on_jump('back', 0)``). Every /clock sample taken is acted on in
        order (``clock_qos``: how /clock is read; the standard clock QoS by default)."""
        self._clocks: list[int] = []
        self.loop.subscribe(ifc.Clock, ifc.CLOCK, clock_qos or ifc.CLOCK_QOS,
                            self._on_any_clock)
        self.enter_loop()
        follower = ClockFollower(self.period_ns, int(round(lookahead_s * 1e9)),
                                 int(round(max_catch_up_s * 1e9)))
        while running():
            self.spin(0.1)
            clocks, self._clocks = self._clocks, []
            for now in clocks:
                periods, jump, skipped = follower.advance(now)
                if jump is not None:
                    on_jump(jump, skipped)
                self.time.advance(now * 1e-9)
                for t_ns in periods:
                    if not self.hold_if_due(t_ns):
                        return
                    fol.publish_period(t_ns, t_ns)

    def _on_any_clock(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns = cdr.decode_clock(data)
        except ValueError:
            return
        if t_ns != self._clock_ns:
            self._clock_ns = t_ns
            self._clocks.append(t_ns)


class RealtimePacer(Pacer):
    """The wall clock (see the module docstring)."""

    realtime = True

    def __init__(self, node: Any, status: StatusReporter, cfg: PacerConfig,
                 common: CommonConfig, default_awaits: Sequence[str] = ()) -> None:
        super().__init__(node, status, cfg, common, default_awaits)
        self.time = RunTime(self.loop.clock.now, cfg.stamp_tolerance_s, cfg.stamp_window_s)
        self.max_late_s = 0.0

    def values(self) -> dict[str, Any]:
        out = super().values()
        if self.max_late_s:
            out['max_late_ms'] = round(1e3 * self.max_late_s, 3)
        return out

    def _wall_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    # -- a source -------------------------------------------------------------------------------
    def run_source(self, src: Source, await_name: str = 'command',
                   name_of: Callable[[Any], str] | None = None) -> None:
        """Step at every deadline with the newest command; a period whose answer had not
        arrived is late. The driver's clock is the loop's without this process' own stalls
        (a sample not published cannot be answered), and stops a period after the last
        published sample: while the simulation itself is late no sample reaches the
        controller, so no answer can come - that is the simulator's overrun, not a lost
        command. It never goes back (the fail-safe's release ramp runs on it)."""
        self.enter_loop()
        self.awaiting: set[Any] = set()
        run = self.loop.clock
        t_start = time.monotonic()
        k = 0
        published_run = run.at(time.monotonic())
        driver_now = -math.inf
        self.awaiting = set(src.publish_period(0, self._wall_ns()))
        while running() and not src.finished():
            deadline = t_start + (k + 1) * self.period_s
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.spin(remaining)
                if not running():
                    return
            late = time.monotonic() - deadline
            if late > OVERRUN_REPORT_S:
                self._report_overrun(late, deadline)
            self.spin(0.0)               # take what arrived meanwhile
            behind = int((time.monotonic() - deadline) / self.period_s)
            if behind > MAX_CATCH_UP:
                self.status.event('schedule', Level.WARN, f'the simulation fell '
                                  f'{behind * self.period_s:.3f} s behind the wall clock: '
                                  f'{behind - MAX_CATCH_UP} periods skipped')
                self.status.count('skipped_periods', behind - MAX_CATCH_UP)
                t_start += (behind - MAX_CATCH_UP) * self.period_s
                behind = MAX_CATCH_UP
            if self.awaiting:
                self.status.count('late')
            self.status.count('overrun_steps', behind)
            for i in range(behind + 1):
                now = min(run.at(deadline + i * self.period_s), published_run + self.period_s)
                driver_now = max(driver_now, now)
                self._driver_now = driver_now
                src.step(driver_now)
                k += 1
            self.awaiting = set(src.publish_period(k * self.period_ns, self._wall_ns()))
            published_run = run.at(time.monotonic())

    def answered(self, key: Any) -> None:
        self.awaiting.discard(key)

    def command_time(self) -> float:
        return self.loop.clock.now()

    def _report_overrun(self, late_s: float, deadline: float) -> None:
        entered, woke, returned = self.loop.last_spin
        self.status.count('long_overruns')
        self.status.info(f'loop {late_s * 1e3:.1f} ms late: last wait asked '
                         f'{(deadline - entered) * 1e3:.1f} ms, woke '
                         f'{(woke - deadline) * 1e3:+.1f} ms from the deadline, handlers '
                         f'{(returned - woke) * 1e3:.1f} ms, since then '
                         f'{(time.monotonic() - returned) * 1e3:.1f} ms', publish=False)

    # -- a responder ----------------------------------------------------------------------------
    def run_responder(self, resp: Responder, inbox: list[Any],
                      process: Callable[[Any, Callable[[int], None]], None],
                      clock: bool = True) -> None:
        """Answer the newest sample (older ones are stale: skipped and counted); the end of a
        run is always acted on; silence is judged on the loop's clock."""
        self.enter_loop()
        while running():
            deadline = resp.next_deadline_s()
            wait = 0.1 if deadline is None else \
                min(0.01, max(0.0, deadline - self.time.now()))
            self.spin(wait)
            if not running():
                return
            if inbox:
                ends = [i for i in inbox if i.end_of_run]
                samples = [i for i in inbox if not i.end_of_run]
                inbox.clear()
                if len(samples) > 1:
                    self.status.count('skipped_stale', len(samples) - 1)
                for item in samples[-1:] + ends:
                    process(item, lambda stamp_ns: None)
            resp.tick()

    # -- a follower -----------------------------------------------------------------------------
    def run_follower(self, fol: Follower, lookahead_s: float, max_catch_up_s: float,
                     on_jump: Callable[[str, int], None], clock_qos: Any = None) -> None:
        """Publish every period stamped with the wall clock; periods not sent on time are
        counted (``late_samples``) and never sent in a burst; the latest wake-up is reported."""
        self.enter_loop()
        t0 = time.monotonic()
        k = 0
        while running():
            late = time.monotonic() - t0 - k * self.period_s
            self.max_late_s = max(self.max_late_s, late)
            fol.publish_period(k * self.period_ns, self._wall_ns())
            k += 1
            delay = t0 + k * self.period_s - time.monotonic()
            if delay < MIN_IDLE_S:
                behind = math.ceil((time.monotonic() + MIN_IDLE_S - t0) / self.period_s)
                self.status.count('late_samples', behind - k)
                k = behind
                delay = t0 + k * self.period_s - time.monotonic()
            time.sleep(max(0.0, delay))


def make_pacer(node: Any, status: StatusReporter, cfg: PacerConfig, common: CommonConfig,
               default_awaits: Sequence[str] = (), clock_topic: str | None = None) -> Pacer:
    """The pacer of ``cfg.mode`` (``clock_topic``: lockstep publishes simulated time there)."""
    if cfg.mode == 'lockstep':
        return LockstepPacer(node, status, cfg, common, default_awaits, clock_topic)
    return RealtimePacer(node, status, cfg, common, default_awaits)
