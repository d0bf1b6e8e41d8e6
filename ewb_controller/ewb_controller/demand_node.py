"""Demand player (``ewb-demand``; ``ros2 run ewb_controller demand``).

Publishes a clamp-force demand profile so a scenario needs no hand-typed messages. In lockstep
mode it publishes the profile on a grid of ``rate_hz`` (set it to the control rate), each sample
stamped with its time, staying ``lookahead_s`` ahead of ``/clock``: the controller answers a
sample once it holds the demand for that time, which makes the run deterministic, and the
lookahead keeps the player off the loop's critical path. In realtime mode it publishes at
``rate_hz`` stamped with the current time, under SCHED_FIFO at ``realtime_priority`` if given,
sleeping at least ``MIN_IDLE_S`` between two samples; samples it did not send because it fell
behind are counted (``late_samples``), and its latest wake-up is reported (``max_late_ms``).

``/clock`` is read with the standard clock QoS (best effort, volatile), so any clock source
drives it. Its catch-up is bounded: a forward jump of more than ``max_catch_up_s`` skips to the
new time (a WARN says how much was skipped), a backward jump restarts from the new time, and the
player publishes at most ``lookahead_s + max_catch_up_s`` of samples per wake-up, so it stays
responsive to a stop signal whatever the clock does.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable

from ewb_controller.demand_profiles import parse_demand_profile
from ewb_msgs_py import cdr, interface as ifc
from ewb_runtime.node import EwbNode, Level
from ewb_runtime.parameters import ParamSpec, config_from_values, param, specs_of
from ewb_runtime.process import running

__all__ = ['DemandConfig', 'DemandNode', 'main']

#: Realtime: the least the player sleeps between two samples, s. It runs under SCHED_FIFO above
#: the recorder and every ordinary process; at a rate its publishes cannot keep up with it
#: would otherwise never yield the CPU. It bounds the player to ~2 kHz (late_samples counts
#: the rest), twice the control rate.
MIN_IDLE_S = 0.0005


@dataclasses.dataclass(frozen=True)
class DemandConfig:
    profile: str = dataclasses.field(default='step:30000', metadata=param(
        'step:F[,T_S] | modified:F[,RISE_S] | sine:MEAN,AMP,HZ | abs:... | csv:PATH (columns '
        't,clamp_force_N); changeable at runtime.', runtime=True, number_or_string=True))
    mode: str = dataclasses.field(default='lockstep', metadata=param(
        'lockstep (follows /clock) or realtime.', choices=ifc.MODES))
    rate_hz: float = dataclasses.field(default=1000.0, metadata=param(
        'Sample rate of the published profile, Hz (lockstep: the control rate).',
        range=(0.1, 100000.0)))
    lookahead_s: float = dataclasses.field(default=0.02, metadata=param(
        'Lockstep: how far ahead of /clock samples are published, s.', range=(0.0, 10.0)))
    max_catch_up_s: float = dataclasses.field(default=1.0, metadata=param(
        'Lockstep: a /clock jump ahead of more than this is skipped, not played, s.',
        range=(0.0, 3600.0)))

    def __post_init__(self) -> None:
        # What one wake-up may publish at once must fit the lockstep readers' histories (the
        # controller's and the recorder's keep ifc.DEEP_DEMAND_QOS.depth): more would drop
        # the oldest unread samples and the run would no longer be the offline run.
        burst = int((self.lookahead_s + self.max_catch_up_s) * self.rate_hz) + 1
        if self.mode == 'lockstep' and burst > ifc.DEEP_DEMAND_QOS.depth:
            raise ValueError(f'lookahead_s={self.lookahead_s!r}: with max_catch_up_s='
                             f'{self.max_catch_up_s!r} at rate_hz={self.rate_hz!r} up to '
                             f'{burst} samples at once, more than a lockstep reader keeps '
                             f'({ifc.DEEP_DEMAND_QOS.depth})')


class DemandNode(EwbNode):
    @classmethod
    def parameter_specs(cls) -> list[ParamSpec]:
        return specs_of(DemandConfig)

    def __init__(self) -> None:
        super().__init__('ewb_demand', self.parameter_specs())
        self.cfg: DemandConfig = config_from_values(DemandConfig, self.values)
        self.profile: Callable[[float], float] = parse_demand_profile(self.values['profile'])
        self.mode = self.cfg.mode
        self.counts.update(published=0, skipped_samples=0, clock_jumps=0, late_samples=0)
        #: Realtime: the latest a sample has been published after it was due, s.
        self.max_late_s = 0.0
        self.encode = cdr.WrenchWriter(self.identity)
        self.pub = self.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                         ifc.demand_qos(self.mode == 'lockstep'))
        self.clock_ns = -1
        self.new_clock = False
        if self.mode == 'lockstep':
            self.subscribe_hot(ifc.Clock, ifc.CLOCK, ifc.CLOCK_QOS, self.on_clock)
        self.get_logger().info(f'EWB demand: {self.values["profile"]}, {self.mode}')

    def validate(self, v: dict[str, Any]) -> None:
        config_from_values(DemandConfig, v)
        parse_demand_profile(v['profile'])

    def apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        if 'profile' in changed:
            self.profile = parse_demand_profile(changed['profile'])

    def ok_message(self) -> str:
        return 'publishing'

    def status_values(self) -> dict[str, Any]:
        out: dict[str, Any] = {'profile': self.values['profile']}
        if self.mode == 'realtime':
            out['max_late_ms'] = f'{1e3 * self.max_late_s:.1f}'
        return out

    def on_clock(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns = cdr.decode_clock(data)
        except ValueError:
            return
        if t_ns != self.clock_ns:
            self.clock_ns = t_ns
            self.new_clock = True

    def publish(self, t_ns: int, t_s: float) -> None:
        self.pub.publish(self.encode(t_ns, self.profile(t_s)))
        self.counts['published'] += 1

    def serve(self) -> None:
        if self.mode == 'lockstep':
            self.serve_lockstep()
        else:
            self.serve_realtime()

    def serve_lockstep(self) -> None:
        period_ns = int(round(1e9 / self.cfg.rate_hz))
        ahead_ns = int(round(self.cfg.lookahead_s * 1e9))
        catch_up_ns = int(round(self.cfg.max_catch_up_s * 1e9))
        j = 0                       # index of the next sample to publish
        seen_ns = -1
        while running():
            self.loop.spin_once(0.1)
            if not self.new_clock:
                continue
            self.new_clock = False
            now_ns = self.clock_ns
            if now_ns < seen_ns:
                # Time went back (a restarted clock, a seek): play on from the new time.
                self.counts['clock_jumps'] += 1
                self.event('clock', Level.WARN, f'/clock went back from {seen_ns * 1e-9:.6f} s '
                           f'to {now_ns * 1e-9:.6f} s: playing on from there')
                j = -(-now_ns // period_ns)
            elif now_ns + ahead_ns - j * period_ns > catch_up_ns + ahead_ns:
                skip_to = now_ns // period_ns
                self.counts['clock_jumps'] += 1
                self.counts['skipped_samples'] += skip_to - j
                self.event('clock', Level.WARN,
                           f'/clock jumped ahead to {now_ns * 1e-9:.6f} s: skipped '
                           f'{skip_to - j} samples (more than {self.cfg.max_catch_up_s:g} s)')
                j = skip_to
            seen_ns = now_ns
            while j * period_ns <= now_ns + ahead_ns and running():
                self.publish(j * period_ns, j * period_ns * 1e-9)
                j += 1

    def serve_realtime(self) -> None:
        # The controller's demand times out (demand_timeout_s, an ERROR): a player left at
        # normal priority beside SCHED_FIFO loops is the inversion the loops' own DDS threads
        # were moved out of; ewb-bringup runs it just below them.
        self.enter_loop(True)
        period = 1.0 / self.cfg.rate_hz
        t0 = time.monotonic()
        k = 0
        clock = self.get_clock()
        while running():
            late = time.monotonic() - t0 - k * period
            self.max_late_s = max(self.max_late_s, late)
            self.publish(clock.now().nanoseconds, time.monotonic() - t0)
            k += 1
            delay = t0 + k * period - time.monotonic()
            if delay < MIN_IDLE_S:
                # Behind (or a rate faster than a publish): the next grid point at least
                # MIN_IDLE_S away, so that a player under SCHED_FIFO never runs busy; no burst
                # of old samples, and the ones not sent are counted.
                behind = math.ceil((time.monotonic() + MIN_IDLE_S - t0) / period)
                self.counts['late_samples'] += behind - k
                k = behind
                delay = t0 + k * period - time.monotonic()
            time.sleep(max(0.0, delay))


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(DemandNode, args)


if __name__ == '__main__':
    main()
