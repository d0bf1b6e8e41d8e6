"""One corner's plant as a pure step: the simulator behind its motor driver, with its I/O ports.

Plain Python and numpy (no rclpy): the plant node wraps it, the offline runner drives it, and
both get the same samples, the same verdicts on every command and the same steps - which is
what makes a lockstep run equal to an offline one, faults included. The caller supplies the
supervision time ``now_s`` (simulated time in lockstep and offline, the loop's clock in
realtime: :mod:`ewb_runtime.timebase`) and never the other way round.

Per period the caller takes :meth:`PlantCore.outputs` (what the plant publishes at t_k: the
encoder samples as its output port lets them out, and the ground truth), hands every command
that arrived to :meth:`PlantCore.on_command`, then calls :meth:`PlantCore.step`.

Command rules (in this order): a malformed sample is refused (WARN); a sample not from the
bound controller (``command_source``, by source tag and DDS publication sequence) is refused
and named (ERROR); a *decline* (the controller answers a sample without a command: it refused
the encoder sample or holds no valid state) is counted and never reaches the driver; the
plant's own input faults (a dropped or lossy command link) apply; a non-finite or implausible
voltage is refused (WARN); a command that answers no sample this plant published is refused, a
late answer to an older sample is counted as stale; only then does the driver see it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable

import numpy as np

from ewb_plant.driver import DriverConfig, DriverMode, DriverStep, MotorDriver
from ewb_plant.friction import FrictionProfile
from ewb_plant.params import EWBParams
from ewb_plant.simulator import EWBSimulator, PlantSample
from ewb_runtime.faults import Fault, LinkFaults
from ewb_runtime.guards import SourceGate
from ewb_runtime.status import EventSink, Level

__all__ = ['PlantCore', 'PlantOutputs', 'EncoderOut', 'PLANT_COUNTERS']

#: Counters every plant reports (0 until something happens).
PLANT_COUNTERS = ('steps', 'published', 'refused_voltage', 'foreign_voltage', 'stale_voltage',
                  'declined', 'dropped_commands', 'late', 'overrun_steps', 'clipped_commands',
                  'guarded_periods', 'failsafe_entries', 'failsafe_periods')


@dataclasses.dataclass(frozen=True)
class EncoderOut:
    """One encoder sample as it goes on the wire (its stamp may lie: a fault)."""

    stamp_ns: int
    motor_angle_rad: float
    motor_rate_rad_s: float


@dataclasses.dataclass(frozen=True)
class PlantOutputs:
    """What the plant publishes at t_k (``t_ns``, its true time)."""

    t_ns: int
    encoder: tuple[EncoderOut, ...]     #: none (a dropped sample), one, or more (extra stamps)
    clamp_force_N: float
    brake_force_N: float
    pad_mu: float
    current_A: float
    voltage_applied_V: float            #: over the step that ended at t_k
    step_energy_J: float                #: of that step
    supply_voltage_V: float
    current_limit_A: float
    clock_ns: int | None                #: /clock to publish now (lockstep), None: not now


class PlantCore:
    """See the module docstring.

    Parameters
    ----------
    params : EWBParams
        The plant's parameters (actuator effects included).
    driver : DriverConfig
        The motor driver's supervision settings.
    pad_mu : FrictionProfile
        mu_p(t).
    screw_efficiency : float
        eta_p.
    period_s : float
        One step.
    sink : EventSink
        Where verdicts and the driver's decisions are reported.
    command_source : str
        Fully qualified name of the controller whose commands are obeyed ('' binds the first).
    faults : iterable of Fault
        This corner's schedule (the plant's own ports take what concerns them).
    seed : int
        The schedule's seed.
    clock_period_s : float
        /clock is due every this much simulated time (0: every period).
    """

    def __init__(self, params: EWBParams, driver: DriverConfig, pad_mu: FrictionProfile,
                 screw_efficiency: float, period_s: float, sink: EventSink,
                 command_source: str = '', faults: Iterable[Fault] = (), seed: int = 0,
                 clock_period_s: float = 0.005) -> None:
        self.params = params
        self.sim = EWBSimulator(params, pad_mu, screw_efficiency)
        self.driver = MotorDriver(params, driver)
        self.period_s = float(period_s)
        self.period_ns = int(round(self.period_s * 1e9))
        self.sink = sink
        self.gate = SourceGate(command_source, 'motor_voltage')
        faults = list(faults)
        self.encoder_port = LinkFaults(faults, 'encoder', self.period_ns, seed)
        self.command_port = LinkFaults(faults, 'command', self.period_ns, seed)
        self.clock_jumps = [f for f in faults if f.kind == 'clock-jump']
        self.clock_period_ns = int(round(clock_period_s * 1e9))
        self.k = 0
        self.last_step: PlantSample | None = None
        self.last_decision: DriverStep | None = None
        self._next_clock_ns = 0
        self._stuck: EncoderOut | None = None
        self._last_out: EncoderOut | None = None
        #: Stamps put on the wire lately (a command must answer one of them), with the true
        #: time of the sample each went out with.
        self._wire: dict[int, int] = {}
        self.last_sample_ns = -1             #: true time of the newest published sample
        self.last_command_ns = -1            #: stamp of the newest command taken
        self.counts = dict.fromkeys(PLANT_COUNTERS, 0)

    # -- time -----------------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.k * self.period_ns

    @property
    def t_s(self) -> float:
        """k * period exactly (not accumulated), as the offline runner has it."""
        return self.k * self.period_s

    # -- outputs --------------------------------------------------------------------------------
    def _encoder_out(self, t_ns: int, wire_ns: int) -> tuple[EncoderOut, ...]:
        theta, omega = self.sim.measurement()
        port = self.encoder_port
        sample = EncoderOut(wire_ns, theta, omega)
        if port:
            if port.active('stale-stamp', t_ns) is not None:
                # A stuck interface sends its last sample before the fault again.
                if self._stuck is None:
                    self._stuck = self._last_out if self._last_out is not None else sample
                sample = self._stuck
            else:
                self._stuck = None
                if port.active('nan-encoder', t_ns) is not None:
                    sample = EncoderOut(wire_ns, math.nan, math.nan)
            out = [] if port.dropped(t_ns) else [sample]
            out += [EncoderOut(s, theta, omega) for s in port.extra_stamps(t_ns, self.period_ns)]
        else:
            out = [sample]
        if out and out[0] is sample and self._stuck is None:
            self._last_out = sample
        return tuple(out)

    def outputs(self, wire_ns: int | None = None) -> PlantOutputs:
        """The samples of t_k; each encoder stamp is remembered as published. ``wire_ns``: the
        stamp a normal sample goes out with (t_k in simulated time; the wall clock in
        realtime)."""
        x = self.sim.state
        if not np.all(np.isfinite(x)):
            raise FloatingPointError('plant state became non-finite')
        t_ns = self.t_ns
        step = self.last_step
        mu = step.pad_mu if step is not None else self.sim.pad_mu_profile(self.sim.t_s)
        force = self.sim.clamp_force_N
        encoder = self._encoder_out(t_ns, t_ns if wire_ns is None else wire_ns)
        for e in encoder:
            self._wire[e.stamp_ns] = t_ns
        if len(self._wire) > 4096:
            for stamp in sorted(self._wire)[:2048]:
                del self._wire[stamp]
        self.last_sample_ns = encoder[0].stamp_ns if encoder else self.last_sample_ns
        clock = None
        if t_ns == 0 or t_ns >= self._next_clock_ns:
            clock = t_ns
            self._next_clock_ns = t_ns + max(self.clock_period_ns, 1)
            for f in self.clock_jumps:
                if f.start_ns <= t_ns < f.start_ns + max(self.clock_period_ns, self.period_ns):
                    clock = t_ns + int(round(f.value * 1e9))
        self.counts['published'] += 1
        return PlantOutputs(
            t_ns, encoder, force, mu * force, mu, float(x[4]),
            step.voltage_applied_V if step is not None else 0.0,
            step.step_energy_J if step is not None else 0.0,
            self.sim.supply_voltage_V, self.params.motor_current_limit_A, clock)

    def malformed(self, why: str, now_s: float) -> None:
        """A command sample that could not be decoded."""
        self.counts['refused_voltage'] += 1
        self.sink.event('refused', Level.WARN, f'refused a malformed motor_voltage: {why}',
                        at_s=now_s)

    def end_of_run_stamp(self) -> int:
        """The stamp of the end-of-run marker (the newest sample's)."""
        return max(self.last_sample_ns, 0)

    def published(self, stamp_ns: int) -> bool:
        """Whether this plant put a sample stamped ``stamp_ns`` on the wire (lately)."""
        return stamp_ns in self._wire

    # -- commands -------------------------------------------------------------------------------
    def on_command(self, stamp_ns: int, source: str, sequence: int | None, voltage_V: float,
                   declined: bool, now_s: float) -> bool:
        """A command sample arrived at ``now_s``. Returns whether it came from the bound
        controller (a lockstep pacer counts those as answers)."""
        why = self.gate.admit(source, sequence)
        if why:
            self.counts['foreign_voltage'] += 1
            self.sink.event('foreign', Level.ERROR, why, at_s=max(stamp_ns * 1e-9, now_s))
            return False
        if declined:
            self.counts['declined'] += 1
            return True
        port = self.command_port
        if port and port.dropped(self._wire.get(stamp_ns, stamp_ns)):
            self.counts['dropped_commands'] += 1
            return True
        if not self.driver.plausible(voltage_V):
            self.counts['refused_voltage'] += 1
            self.sink.event('refused', Level.WARN,
                            f'refused motor_voltage={voltage_V!r} (stamp {stamp_ns * 1e-9:.6f} '
                            f's): not finite or beyond '
                            f'{self.driver.config.implausible_voltage_factor:g} x U_max; the '
                            'previous command stays in force until it times out', at_s=now_s)
            return True
        if stamp_ns <= self.last_command_ns or stamp_ns not in self._wire:
            if stamp_ns in self._wire or 0 <= stamp_ns < self.last_sample_ns:
                self.counts['stale_voltage'] += 1     # a late answer to an older sample
            else:
                self.counts['refused_voltage'] += 1
                self.sink.event('refused', Level.WARN,
                                f'refused motor_voltage stamped {stamp_ns * 1e-9:.9f} s: '
                                'answers no sample this plant published', at_s=now_s)
            return True
        self.last_command_ns = stamp_ns
        self.driver.command(voltage_V, now_s)
        return True

    # -- one period -----------------------------------------------------------------------------
    def step(self, now_s: float) -> PlantSample:
        """The driver decides the voltage from the encoder at ``now_s``; the model steps one
        period; the plant's time becomes t_k+1."""
        theta, omega = self.sim.measurement()
        d = self.driver.step(now_s, theta, omega)
        self.last_decision = d
        sink = self.sink
        if d.entered_failsafe:
            peer = self.gate.bound or self.gate.expected or 'any controller'
            age = (f'for {d.command_age_s * 1e3:.1f} ms' if math.isfinite(d.command_age_s)
                   else 'ever')
            sink.set_state('command', Level.ERROR,
                           f'no valid command from {peer} {age} (timeout '
                           f'{self.driver.config.command_timeout_s * 1e3:g} ms): fail-safe, '
                           f'releasing from {theta:.1f} rad', at_s=now_s)
        elif d.left_failsafe:
            sink.resolve_state('command', 'commands resumed: fail-safe left, commands applied '
                               'again', at_s=now_s)
        if d.mode is DriverMode.FAILSAFE:
            self.counts['failsafe_periods'] += 1
        self.counts['failsafe_entries'] = self.driver.failsafe_entries
        if d.guarded:
            self.counts['guarded_periods'] += 1
            sink.event('guard', Level.WARN, f'over-force guard limited the command at '
                       f'{theta:.1f} rad (guard {self.driver.guard_angle_rad:.1f} rad)',
                       at_s=now_s)
        if d.clipped:
            self.counts['clipped_commands'] += 1
            sink.event('clipped', Level.WARN, f'command clipped to +-{self.driver.u_max:g} V',
                       at_s=now_s)
        sample = self.sim.step(d.voltage_V, self.period_s)
        self.k += 1
        self.sim.t_s = self.t_s
        self.counts['steps'] += 1
        self.last_step = sample
        return sample
