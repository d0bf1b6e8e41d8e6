"""One corner's controller as a pure step: validate the inputs, align them, run the law.

Plain Python (no rclpy): the controller node wraps it, the offline runner drives it, so both
validate, align and answer alike - a lockstep run equals an offline one, faults included. The
mode is not known here: the caller's time base (:mod:`ewb_runtime.timebase`) says what time it
is, when a sample takes effect, and which stamps are plausible.

Inputs, each through its own guards (refused samples never act):

* **encoder**: only from ``encoder_source`` (source tag and DDS publication sequence); the
  stamp on the period grid / in the window and moving on; angle and rate finite and inside the
  actuator's physical range. A refused sample of the bound plant is *declined* - answered
  without a command (the driver treats that as no command; a lockstep plant steps on it) - and
  does not reset the silence timer. The end-of-run marker ends the run: silence after it is
  no fault.
* **demand**: only from ``demand_source``; finite, in ``[0, max_clamp_force_N]``; a stale one
  follows :class:`~ewb_controller.inputs.DemandPolicy` (hold, then ramp to the safe demand).
* **clamp force** (the PI baseline's sensor) and **supply voltage** (``supply_measurement``):
  from the encoder's writer, finite.

Encoder silence longer than ``encoder_timeout_s`` (counted from the last valid sample) is an
ERROR; the law's adaptation is held and nothing is commanded until valid samples resume.

Output faults of the schedule (``lie:controller:V``) replace the command here, by the sample's
time: the suite's own controller can be made to lie on time.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable

from ewb_controller.base import NEEDS_CLAMP_FORCE, ControlOutput, Controller, Measurement
from ewb_controller.inputs import DemandPolicy, DemandState, DemandWatch, StampedInput
from ewb_msgs_py.cdr import END_OF_RUN
from ewb_msgs_py.names import PAD_FRAME
from ewb_plant.driver import TIME_RESOLUTION_S
from ewb_plant.model import measurement_limits
from ewb_plant.params import EWBParams
from ewb_runtime.faults import Fault
from ewb_runtime.guards import SourceGate, in_range
from ewb_runtime.status import EventSink, Level
from ewb_runtime.timebase import TimeBase

__all__ = ['ControllerCore', 'Answer', 'EncoderIn', 'CONTROLLER_COUNTERS']

CONTROLLER_COUNTERS = ('answered', 'declined', 'published_voltage', 'refused_encoder',
                       'foreign_encoder', 'refused_demand', 'foreign_demand', 'encoder_timeouts',
                       'demand_timeouts', 'skipped_stale', 'saturated_periods', 'refused_force',
                       'refused_supply', 'lied', 'without_estimates')


@dataclasses.dataclass(frozen=True)
class EncoderIn:
    """An encoder sample of the bound plant, judged on arrival, waiting to be acted on."""

    stamp_ns: int
    motor_angle_rad: float
    motor_rate_rad_s: float
    timed: bool                      #: its stamp passed the rules: it marks time
    refusal: str | None              #: why it is refused (None: valid)
    end_of_run: bool = False


@dataclasses.dataclass(frozen=True)
class Answer:
    """What the controller sends for one encoder sample: a command, or a decline."""

    stamp_ns: int
    voltage_V: float | None          #: None: declined (no command)
    output: ControlOutput | None     #: the law's output (estimates), when it ran
    demand_N: float = math.nan       #: the demand the law tracked


class ControllerCore:
    """See the module docstring.

    Parameters
    ----------
    law : Controller
        A fresh law (the node or runner built it).
    params : EWBParams
        Design parameters (the actuator's range, the demand limit).
    time : TimeBase
        The caller's time base.
    sink : EventSink
        Where verdicts and states are reported.
    period_s : float
        The control period (the encoder's stamp grid).
    encoder_source, demand_source : str
        Fully qualified writer names ('' binds the first writer seen).
    policy : DemandPolicy
        The stale-demand policy.
    encoder_timeout_s : float
        Encoder silence longer than this is an ERROR.
    supply_measurement : bool
        Saturate at the measured supply (``ewb/supply_voltage``).
    faults : iterable of Fault
        This corner's schedule; the controller's output takes ``lie`` faults.
    """

    def __init__(self, law: Controller, params: EWBParams, time: TimeBase, sink: EventSink,
                 period_s: float, encoder_source: str = '', demand_source: str = '',
                 policy: DemandPolicy | None = None, encoder_timeout_s: float = 0.05,
                 supply_measurement: bool = False, faults: Iterable[Fault] = ()) -> None:
        self.law = law
        self.params = params
        self.time = time
        self.sink = sink
        self.period_ns = int(round(period_s * 1e9))
        self.encoder_timeout_s = float(encoder_timeout_s)
        self.max_force_N = params.max_clamp_force_N
        self.theta_max, self.omega_max = measurement_limits(params)
        self.encoder_gate = SourceGate(encoder_source, 'encoder')
        self.demand_gate = SourceGate(demand_source, 'demand')
        # A wrench is tagged with the frame it is expressed in, not with its writer: the
        # force sensor's samples must be the pad's. The supply is tagged by the plant.
        self.aux_gates = {'force': SourceGate(PAD_FRAME, 'clamp_force'),
                          'supply': SourceGate(encoder_source, 'supply_voltage')}
        self.encoder_stamps = time.periodic_gate('encoder sample', self.period_ns)
        self.demand_stamps = time.aperiodic_gate('demand')
        self.force_stamps = time.aperiodic_gate('clamp_force')
        self.supply_stamps = time.aperiodic_gate('supply_voltage')
        self.needs_force = NEEDS_CLAMP_FORCE in law.needs
        self.demand = StampedInput('demand')
        self.aux = {'demand': self.demand}
        if self.needs_force:
            self.aux['force'] = StampedInput('force')
        if supply_measurement:
            self.aux['supply'] = StampedInput('supply')
        self.watch = DemandWatch(DemandPolicy() if policy is None else policy)
        self.lies = [f for f in faults if f.kind == 'lie']
        self.counts = dict.fromkeys(CONTROLLER_COUNTERS, 0)
        self.pending_config: Any = None
        self.silent = False
        self.plant_ended = False
        self.last_valid_s: float | None = None
        self.last_theta = 0.0
        self.last_out: ControlOutput | None = None
        self.demand_N = 0.0
        self.demand_state = DemandState.NONE
        self._watched_stamp = -1
        self.silent_for_s = 0.0

    # -- inputs ---------------------------------------------------------------------------------
    def _refuse(self, key: str, message: str) -> None:
        self.counts[key] += 1
        self.sink.event(key, Level.WARN, message, at_s=self.time.now())

    def malformed(self, what: str, why: str) -> None:
        """A sample that could not be decoded (no stamp to answer)."""
        self._refuse(f'refused_{what}', f'refused a malformed {what} sample: {why}')

    def on_encoder(self, stamp_ns: int, source: str, sequence: int | None,
                   names: tuple[str, ...], position: tuple[float, ...],
                   velocity: tuple[float, ...]) -> EncoderIn | None:
        """An encoder sample as it arrives: judged now (the writer's gates keep their order),
        acted on by :meth:`process` when the pacer gets to it. None: not the bound plant's
        (reported at once, never answered)."""
        why = self.encoder_gate.admit(source, sequence)
        if why:
            self.counts['foreign_encoder'] += 1
            self.sink.event('foreign_encoder', Level.ERROR, why,
                            at_s=self.time.effective(stamp_ns))
            return None
        if names == (END_OF_RUN,):
            return EncoderIn(stamp_ns, math.nan, math.nan, False, None, end_of_run=True)
        why = self.encoder_stamps.check(stamp_ns, self.time.reference_ns())
        if why:
            return EncoderIn(stamp_ns, math.nan, math.nan, False, why)
        if not position or not velocity:
            return EncoderIn(stamp_ns, math.nan, math.nan, True,
                             'refused an encoder sample without position/velocity')
        theta, omega = position[0], velocity[0]
        if not (in_range(theta, -self.theta_max, self.theta_max)
                and in_range(omega, -self.omega_max, self.omega_max)):
            return EncoderIn(stamp_ns, theta, omega, True,
                             f'refused encoder sample theta={theta!r} rad, omega={omega!r} '
                             f"rad/s: not finite or outside the actuator's range "
                             f'(+-{self.theta_max:.0f} rad, +-{self.omega_max:.0f} rad/s)')
        return EncoderIn(stamp_ns, theta, omega, True, None)

    def process(self, item: EncoderIn, advance: Callable[[int], None] | None = None
                ) -> Answer | None:
        """Act on an encoder sample: the answer (a command, or a decline), or None (the end of
        the plant's run). ``advance(stamp_ns)`` lets the caller's time reach a plausibly
        stamped sample first (a lockstep pacer judges silence up to it there)."""
        if item.end_of_run:
            self.plant_ended = True
            self.sink.resolve_state('encoder', 'the plant ended its run: encoder silence is no '
                                    'fault now', at_s=self.time.now())
            return None
        if item.timed and advance is not None:
            advance(item.stamp_ns)
        if item.refusal is not None:
            self._refuse('refused_encoder', item.refusal)
            self.counts['declined'] += 1
            return Answer(item.stamp_ns, None, None)
        self.last_valid_s = self.time.effective(item.stamp_ns)
        self.plant_ended = False
        if self.silent:
            self.silent = False
            self.sink.resolve_state('encoder', 'encoder samples resumed', at_s=self.time.now())
        return self.answer(item)

    def on_demand(self, stamp_ns: int, source: str, sequence: int | None, value: float) -> None:
        why = self.demand_gate.admit(source, sequence)
        if why:
            self.counts['foreign_demand'] += 1
            self.sink.event('foreign_demand', Level.ERROR, why,
                            at_s=self.time.effective(stamp_ns))
            return
        why = self.demand_stamps.check(stamp_ns, self.time.reference_ns())
        if why:
            self._refuse('refused_demand', why)
            return
        self.demand.arrived(stamp_ns)
        if not (math.isfinite(value) and 0.0 <= value <= self.max_force_N):
            self._refuse('refused_demand',
                         f'refused clamp_force_demand={value!r} N at {stamp_ns * 1e-9:.6f} s: '
                         f'must be finite and in [0, {self.max_force_N:g}]; '
                         f'{self.demand_N:g} N stays in force')
            return
        self.demand.add(stamp_ns, value, self.time.effective(stamp_ns))

    def _on_aux(self, name: str, stamp_ns: int, source: str, value: float, ok: bool) -> None:
        gate = self.force_stamps if name == 'force' else self.supply_stamps
        aux = self.aux.get(name)
        if aux is None:
            return
        if self.aux_gates[name].admit(source) or gate.check(stamp_ns) is not None:
            self.counts[f'refused_{name}'] += 1
            return
        aux.arrived(stamp_ns)
        if not ok:
            self.counts[f'refused_{name}'] += 1
            return
        aux.add(stamp_ns, value, self.time.effective(stamp_ns))

    def on_force(self, stamp_ns: int, source: str, value: float) -> None:
        self._on_aux('force', stamp_ns, source, value, math.isfinite(value))

    def on_supply(self, stamp_ns: int, source: str, volts: float) -> None:
        self._on_aux('supply', stamp_ns, source, volts, math.isfinite(volts) and volts >= 0.0)

    def missing(self, stamp_ns: int) -> list[str]:
        """Inputs whose stream has not reached ``stamp_ns`` yet (a lockstep pacer waits)."""
        return [n for n, s in self.aux.items() if s.reached_ns < stamp_ns]

    # -- the demand in force --------------------------------------------------------------------
    def demand_now(self) -> float:
        """The demand the law tracks now, under the stale-demand policy (states reported)."""
        now = self.time.now()
        value, eff, stamp = self.demand.in_force(now)
        if eff is not None and stamp != self._watched_stamp:
            self._watched_stamp = stamp
            self.watch.on_valid(value, eff)
        demand, state = self.watch.demand(now)
        self.demand_N = demand
        if state != self.demand_state:
            self._demand_state_changed(state, now)
        return demand

    def _demand_state_changed(self, state: DemandState, now: float) -> None:
        self.demand_state = state
        p = self.watch.policy
        if state in (DemandState.HOLDING, DemandState.RAMPING, DemandState.SAFE):
            if state is DemandState.HOLDING:
                self.counts['demand_timeouts'] += 1
            self.sink.set_state('demand', Level.ERROR,
                                f'demand stale (no valid demand for more than '
                                f'{p.demand_timeout_s:g} s): {state.value} - '
                                f'{self.watch.value_N:g} N held {p.demand_hold_s:g} s, then '
                                f'ramped to {p.demand_safe_N:g} N at {p.demand_ramp_N_per_s:g} '
                                'N/s', at_s=now)
        elif state is DemandState.FRESH:
            self.sink.resolve_state('demand', 'valid demands resumed', at_s=now)

    # -- answers --------------------------------------------------------------------------------
    def answer(self, sample: EncoderIn) -> Answer:
        """Run the law for ``sample`` at the time base's now (its period)."""
        if self.pending_config is not None:
            cfg, self.pending_config = self.pending_config, None
            self.law = self.law.reconfigure(cfg)
        t_s = self.time.law_time(sample.stamp_ns)
        demand = self.demand_now()
        now = self.time.now()
        force = self.aux['force'].in_force(now)[0] if 'force' in self.aux else math.nan
        supply = self.aux['supply'].in_force(now)[0] if 'supply' in self.aux else math.nan
        meas = Measurement(sample.motor_angle_rad, sample.motor_rate_rad_s,
                           clamp_force_N=force, supply_voltage_V=supply)
        self.last_theta = sample.motor_angle_rad
        out = None if self.needs_force and not math.isfinite(force) else \
            self.law.update(t_s, meas, demand)
        if out is None or not math.isfinite(out.voltage_V):
            # Never a non-finite command: the law's holding voltage, without estimates.
            self.sink.event('law', Level.WARN, 'control law produced no finite output: '
                            'answered with its holding voltage', at_s=now)
            hold = getattr(self.law, 'hold_voltage', None)
            volts = float(hold(meas)) if hold is not None else 0.0
            return self._command(Answer(sample.stamp_ns, volts, None, demand))
        self.counts['answered'] += 1
        if out.saturated:
            self.counts['saturated_periods'] += 1
        if not all(math.isfinite(v) for v in (out.pad_mu_hat, out.clamp_force_hat_N,
                                              out.brake_force_hat_N)):
            # A law with no estimate (NaN) still commands, as it does offline; what goes on
            # the wire is never a non-finite number, so its estimates are not published.
            if not self.counts['without_estimates']:
                self.sink.event('law', Level.WARN, 'control law gave no finite estimates: its '
                                'commands go out, no pad_mu or clamp-force estimate', at_s=now)
            self.counts['without_estimates'] += 1
            return self._command(Answer(sample.stamp_ns, out.voltage_V, None, demand))
        self.last_out = out
        return self._command(Answer(sample.stamp_ns, out.voltage_V, out, demand))

    def _command(self, answer: Answer) -> Answer:
        t_ns = int(round(self.time.law_time(answer.stamp_ns) * 1e9))
        for f in self.lies:
            if f.active(t_ns):
                self.counts['lied'] += 1
                return dataclasses.replace(answer, voltage_V=f.value)
        return answer

    def published(self) -> None:
        self.counts['published_voltage'] += 1

    # -- time passing ---------------------------------------------------------------------------
    def tick(self) -> None:
        """Time passes (the time base's now): encoder silence and the demand's state."""
        now = self.time.now()
        if self.counts['answered'] and not self.plant_ended:
            self.demand_now()
        if (self.silent or self.plant_ended or not self.counts['answered']
                or self.last_valid_s is None):
            return
        silent_for = now - self.last_valid_s
        if silent_for <= self.encoder_timeout_s + TIME_RESOLUTION_S:
            return
        self.silent = True
        self.silent_for_s = silent_for
        self.counts['encoder_timeouts'] += 1
        hold = getattr(self.law, 'hold_voltage', None)
        equilibrium = hold(Measurement(self.last_theta, 0.0)) if hold is not None else math.nan
        # A restarted plant starts a new stamp sequence and a new DDS sequence.
        self.encoder_stamps.restart()
        self.encoder_gate.restart()
        peer = self.encoder_gate.bound or self.encoder_gate.expected or 'its plant'
        self.sink.set_state('encoder', Level.ERROR,
                            f'encoder of {peer} silent for {silent_for * 1e3:.1f} ms (timeout '
                            f'{self.encoder_timeout_s * 1e3:g} ms): adaptation held, no command '
                            f'sent (the driver releases); equilibrium would be '
                            f'{equilibrium:.3f} V', at_s=now)

    def next_deadline_s(self) -> float | None:
        """When encoder silence would become an ERROR (None: nothing to time out on)."""
        if (self.silent or self.plant_ended or not self.counts['answered']
                or self.last_valid_s is None):
            return None
        return self.last_valid_s + self.encoder_timeout_s
