"""Plant node: the full-model EWB and its motor driver on ROS 2 (``ewb-plant``;
``ros2 run ewb_plant plant``).

Modes
-----
lockstep
    Deterministic, faster than real time: the plant publishes the sample at t_k (encoder,
    ground truth, simulated time), then advances one period when the voltage command answering
    t_k arrives. If none arrives within ``lockstep_timeout_s`` of wall time it steps without one
    at real-time pace, and the driver times the command out in simulated time (fail-safe), as it
    would in a car.
realtime
    The plant steps on a wall-clock schedule at ``rate_hz`` with the newest valid command
    (zero-order hold); a period whose command for the previous sample had not arrived in time is
    counted as late.

Commands pass the driver's supervision (:mod:`ewb_plant.driver`): only the bound controller's
(``command_source``, by the sample's source tag; a second writer is an ERROR naming both),
only answers to a sample this plant published, finite and plausible; a command older than
``command_timeout_s`` is never applied - the driver releases the brake (fail-safe) and reports
ERROR; an over-force guard keeps the clamp force below ``max_clamp_force_N``.

The simulation starts when ``autostart`` finds a controller (an encoder subscriber and a voltage
publisher), or when the ``~/start`` service (std_srvs/Trigger) is called.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from typing import Any

import numpy as np
from std_srvs.srv import Trigger

from ewb_msgs_py import cdr, interface as ifc
from ewb_plant.driver import DriverConfig, DriverMode, MotorDriver
from ewb_plant.friction import parse_mu_profile
from ewb_plant.params import EFFECT_KEYS, EWBParams, ParameterError, check_pad_mu, load_params
from ewb_plant.simulator import EWBSimulator
from ewb_runtime.node import EwbNode, Level, resolve_name
from ewb_runtime.parameters import ParamSpec, config_from_values, param, specs_of
from ewb_runtime.guards import SourceGate
from ewb_runtime.process import running

__all__ = ['PlantConfig', 'PlantNode', 'main', 'RoundTrips']

#: Realtime: a boundary this late is reported with where the time went (issue 9's profiling).
OVERRUN_REPORT_S = 0.005
#: Realtime: a plant at most this many periods behind the wall clock lives them all (the
#: driver holds the command over them); further behind, the gap is skipped and reported.
MAX_CATCH_UP = 200


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    params_file: str = dataclasses.field(default='', metadata=param(
        'EWB parameter YAML; empty for the shipped nominal set.'))
    pad_mu: str = dataclasses.field(default='0.35', metadata=param(
        'Plant pad friction mu_p: a number, sine:MEAN,AMP,HZ, step:BEFORE,AFTER,T_S or '
        'csv:PATH. Changeable at runtime.', runtime=True, number_or_string=True))
    screw_efficiency: float = dataclasses.field(default=0.65, metadata=param(
        'Plant screw efficiency eta_p. Changeable at runtime.', range=(0.01, 1.0),
        runtime=True))
    rate_hz: float = dataclasses.field(default=1000.0, metadata=param(
        'Control rate: one plant step per period, Hz.', range=(1.0, 100000.0)))
    mode: str = dataclasses.field(default='lockstep', metadata=param(
        'lockstep (deterministic, publishes simulated time) or realtime.', choices=ifc.MODES))
    duration_s: float = dataclasses.field(default=0.0, metadata=param(
        'Stop stepping after this much simulated time; 0 runs on.', range=(0.0, 1.0e6)))
    clock: str = dataclasses.field(default='global', metadata=param(
        'Lockstep: publish simulated time on /clock (global: one corner), on ewb/clock '
        '(corner: several corners, a clock authority publishes /clock), or not at all.',
        choices=('global', 'corner', 'none')))
    clock_period_s: float = dataclasses.field(default=0.005, metadata=param(
        'Lockstep: simulated time is published every this much of it, s.', range=(0.0, 1.0)))
    autostart: bool = dataclasses.field(default=True, metadata=param(
        'Start once a controller is connected; otherwise wait for the ~/start service.'))
    command_source: str = dataclasses.field(default='ewb_controller', metadata=param(
        "Node whose commands are obeyed (a relative name resolves in this node's "
        'namespace); empty binds the first writer.'))
    lockstep_timeout_s: float = dataclasses.field(default=2.0, metadata=param(
        'Lockstep: wall time to wait for the answer to a sample before stepping without '
        'it, s.', range=(0.001, 3600.0)))


def effect_specs() -> list[ParamSpec]:
    """The actuator effects of the parameter file (issue 10) as node parameters: each one set
    to other than its default overrides the file (tables as YAML text, ``[[x, y], ...]``)."""
    out = []
    for f in dataclasses.fields(EWBParams):
        if f.name not in EFFECT_KEYS:
            continue
        table = f.metadata.get('kind') is tuple
        out.append(ParamSpec(f.name, '' if table else f.default,
                             f'{f.metadata["doc"]} Overrides the parameter file when set.'))
    return out


def apply_effects(params: EWBParams, values: dict[str, Any]) -> EWBParams:
    """``params`` with the effect parameters that were set (ParameterError naming one)."""
    import yaml
    changes: dict[str, Any] = {}
    for spec in effect_specs():
        value = values[spec.name]
        if value == spec.default:
            continue
        if spec.default == '':
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                raise ParameterError(spec.name, value, 'not a YAML list of [x, y] rows') \
                    from None
        changes[spec.name] = value
    return params.replace(**changes) if changes else params


class RoundTrips:
    """Encoder-published to command-received times, in a fixed histogram (bounded memory).

    Small on purpose: the status message reads the percentiles from the 1 kHz loop's thread
    when an ERROR is new, and a cumulative sum over 200k bins cost a millisecond there.
    """

    BIN_US = 5.0
    BINS = 20_000                     # up to 100 ms; anything later lands in the last bin

    def __init__(self) -> None:
        self.hist = np.zeros(self.BINS, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, seconds: float) -> None:
        self.hist[min(self.BINS - 1, int(seconds * 1e6 / self.BIN_US))] += 1
        self.n += 1
        self.max_s = max(self.max_s, seconds)

    def percentiles_us(self, *qs: float) -> list[float]:
        if not self.n:
            return [math.nan for _ in qs]
        cum = np.cumsum(self.hist)
        return [(int(np.searchsorted(cum, q / 100.0 * self.n)) + 0.5) * self.BIN_US for q in qs]

    def percentile_us(self, q: float) -> float:
        return self.percentiles_us(q)[0]


class PlantNode(EwbNode):
    @classmethod
    def parameter_specs(cls) -> list[ParamSpec]:
        return [*specs_of(PlantConfig), *specs_of(DriverConfig), *effect_specs()]

    def __init__(self) -> None:
        super().__init__('ewb_plant', self.parameter_specs())
        v = self.values
        self.cfg: PlantConfig = config_from_values(PlantConfig, v)
        self.params = self._params
        self.driver = MotorDriver(self.params, config_from_values(DriverConfig, v))
        self.sim = EWBSimulator(self.params, parse_mu_profile(v['pad_mu']),
                                v['screw_efficiency'])
        self.mode = self.cfg.mode
        self.dt = 1.0 / self.cfg.rate_hz
        self.dt_ns = int(round(self.dt * 1e9))
        self.steps_total = int(round(self.cfg.duration_s / self.dt))
        self.step_index = 0
        for key in ('steps', 'published', 'refused_voltage', 'foreign_voltage', 'stale_voltage',
                    'late', 'overrun_steps', 'clipped_commands', 'guarded_periods',
                    'failsafe_entries', 'failsafe_periods'):
            self.counts[key] = 0
        self.command_source = resolve_name(self.cfg.command_source, self.get_namespace())
        self.gate = SourceGate(self.command_source, 'motor_voltage')
        self.started = False
        self.finished = False
        self.end_sent = False
        self.t_run_start = 0.0
        self.run_wall_s = 0.0
        self.next_clock_ns = 0
        self.round_trips = RoundTrips()
        # Stamps of the samples published lately: a command must answer one of them.
        self.recent: collections.deque[int] = collections.deque(maxlen=256)
        self.last_command_ns = -1
        self.answered_ns = -1          # lockstep: the sample whose answer arrived
        self.answer_V = 0.0
        self.published_at = 0.0
        # Realtime, on the loop's clock without this process' own stalls (the driver's clock):
        # when the last sample went out, and the driver's time, which never goes back.
        self.published_at_run = 0.0
        self.driver_now = -math.inf
        self.last_sample_ns = 0

        self.encode_encoder = cdr.EncoderWriter(self.identity)
        self.encode_wrench = cdr.WrenchWriter(ifc.PAD_FRAME)
        self.encode_vector = cdr.Vector3Writer(self.identity)
        q = ifc.control_qos(self.mode == 'lockstep')
        self.pub_encoder = self.create_publisher(ifc.JointState, ifc.ENCODER, q)
        self.pub_force = self.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE, q)
        self.pub_mu = self.create_publisher(ifc.Vector3Stamped, ifc.PAD_MU, q)
        self.pub_motor = self.create_publisher(ifc.Vector3Stamped, ifc.PLANT_MOTOR, q)
        # The drive's measured supply, only when the supply is modelled (the controller then
        # saturates at it instead of U_max).
        self.pub_supply = (self.create_publisher(ifc.Vector3Stamped, ifc.SUPPLY_VOLTAGE, q)
                           if self.sim.has_supply_model else None)
        self.pub_clock = None
        if self.mode == 'lockstep' and self.cfg.clock != 'none':
            topic = ifc.CLOCK if self.cfg.clock == 'global' else ifc.CORNER_CLOCK
            self.pub_clock = self.create_publisher(ifc.Clock, topic, ifc.CLOCK_PUBLISH_QOS)
        self.sub_voltage = self.subscribe_hot(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE, q,
                                              self.on_voltage)
        self.voltage_topic = self.sub_voltage.topic_name
        self.create_service(Trigger, ifc.START_SERVICE, self._on_start)
        self.create_service(Trigger, ifc.CLEAR_FAILSAFE_SERVICE, self._on_clear_failsafe)
        if self.mode == 'lockstep':       # never in realtime: GRAPH_CHECK_NOTE
            self.create_timer(0.5, lambda: self.check_writers(
                self.voltage_topic, self.gate.bound or self.command_source, 'writers'),
                clock=self.steady)
        from ewb_plant.actuator import needs_substeps
        if self.mode == 'realtime' and needs_substeps(self.params) and self.cfg.rate_hz > 200:
            # Measured here: 0.5-1 ms per step with contact, a stiffness table, a current limit
            # or a supply resistance (8 sub-steps of the nonlinear stage, in numpy).
            self.get_logger().warn(
                f'actuator effects {", ".join(self.params.effects_on)} need sub-steps (~0.5-1 '
                f'ms per plant step): realtime at {self.cfg.rate_hz:g} Hz will fall behind; use '
                'lockstep or a lower rate_hz')
        self.get_logger().info(
            f'EWB plant: {self.mode}, {self.cfg.rate_hz:g} Hz, mu_p={v["pad_mu"]}, '
            f'eta_p={v["screw_efficiency"]}, commands from {self.command_source or "any"}, '
            f'actuator effects: {", ".join(self.params.effects_on) or "none (the paper)"}')

    # -- parameters -----------------------------------------------------------------------------
    def validate(self, v: dict[str, Any]) -> None:
        if not hasattr(self, '_params'):
            self._params = apply_effects(load_params(v['params_file'] or None), v)
        config_from_values(PlantConfig, v)
        config_from_values(DriverConfig, v)
        try:
            profile = parse_mu_profile(v['pad_mu'])
        except (ValueError, OSError) as exc:
            raise ValueError(f'pad_mu={v["pad_mu"]!r}: {exc}') from None
        horizon = max(float(v['duration_s']), 10.0)
        for t in np.linspace(0.0, horizon, 401):
            try:
                check_pad_mu(self._params, profile(float(t)), 'pad_mu')
            except ParameterError as exc:
                raise ValueError(f'pad_mu={v["pad_mu"]!r} at t={t:.3g} s: {exc.reason}') from None
        eta = v['screw_efficiency']
        if not (isinstance(eta, float) and math.isfinite(eta) and 0.0 < eta <= 1.0):
            raise ValueError(f'screw_efficiency={eta!r}: must lie in (0, 1]')

    def apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        # Attribute assignment is atomic: the loop thread sees the old or the new profile.
        if 'pad_mu' in changed:
            self.sim.pad_mu_profile = parse_mu_profile(changed['pad_mu'])
        if 'screw_efficiency' in changed:
            self.sim.screw_efficiency = float(changed['screw_efficiency'])

    # -- services, diagnostics ------------------------------------------------------------------
    def _on_start(self, request: Any, response: Any) -> Any:
        self.started = True
        response.success, response.message = True, 'started'
        return response

    def _on_clear_failsafe(self, request: Any, response: Any) -> Any:
        response.success = self.driver.clear_latch()
        response.message = ('latch cleared: the driver returns to normal once commands flow'
                            if response.success else 'no latched fail-safe')
        return response

    def ok_message(self) -> str:
        if self.finished:
            return 'finished'
        return 'running' if self.started else 'waiting for start'

    def stop_message(self) -> str:
        return 'finished' if self.finished else 'stopped'

    def status_values(self) -> dict[str, Any]:
        rt = self.round_trips
        out: dict[str, Any] = {
            'mode': self.mode, 'sim_time_s': self.step_index * self.dt,
            'clamp_force_N': self.sim.clamp_force_N,
            'pad_mu': self.sim.pad_mu_profile(self.step_index * self.dt),
            'driver': self.driver.mode.value, 'command_source': self.gate.bound or '',
            'run_wall_s': round((time.monotonic() - self.t_run_start) if self.started
                                and not self.finished else self.run_wall_s, 6)}
        if rt.n:
            p50, p99 = rt.percentiles_us(50, 99)
            out.update(rtt_p50_us=p50, rtt_p99_us=p99, rtt_max_us=round(rt.max_s * 1e6, 1))
        return out

    # -- commands -------------------------------------------------------------------------------
    def on_voltage(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, u, _, _ = cdr.decode_vector3(data)
        except ValueError as exc:
            self.event('refused', Level.WARN, f'refused a malformed motor_voltage: {exc}',
                       'refused_voltage')
            return
        why = self.gate.admit(source, info.get('publication_sequence_number'))
        if why:
            self.event('foreign', Level.ERROR, why, 'foreign_voltage')
            return
        if not self.driver.plausible(u):
            self.event('refused', Level.WARN,
                       f'refused motor_voltage={u!r} (stamp {t_ns * 1e-9:.6f} s): not finite '
                       f'or beyond {self.driver.config.implausible_voltage_factor:g} x U_max; '
                       'the previous command stays in force until it times out',
                       'refused_voltage')
            return
        if t_ns <= self.last_command_ns or t_ns not in self.recent:
            if t_ns in self.recent or 0 <= t_ns < self.last_sample_ns:
                self.count('stale_voltage')      # a late answer to an older sample
            else:
                self.event('refused', Level.WARN,
                           f'refused motor_voltage stamped {t_ns * 1e-9:.9f} s: answers no '
                           'sample this plant published', 'refused_voltage')
            return
        self.last_command_ns = t_ns
        if self.mode == 'lockstep':
            self.driver.command(u, t_ns * 1e-9)
            self.answered_ns = t_ns
        else:
            self.driver.command(u, self.loop.clock.now())
            if t_ns == self.last_sample_ns:
                self.round_trips.add(time.monotonic() - self.published_at)
                self.answered_ns = t_ns

    # -- the loop -------------------------------------------------------------------------------
    def publish_sample(self, t_ns: int, pad_mu: float, voltage: float, energy: float) -> None:
        x = self.sim.state
        if not np.all(np.isfinite(x)):
            raise FloatingPointError('plant state became non-finite')
        theta, omega = self.sim.measurement()
        force = self.sim.clamp_force_N
        mu_now = pad_mu if math.isfinite(pad_mu) else self.sim.pad_mu_profile(self.sim.t_s)
        self.recent.append(t_ns)
        self.last_sample_ns = t_ns
        # The encoder first: it is what the controller waits for.
        self.pub_encoder.publish(self.encode_encoder(t_ns, theta, omega))
        self.published_at = time.monotonic()
        self.published_at_run = self.loop.clock.at(self.published_at)
        self.pub_force.publish(self.encode_wrench(t_ns, force, mu_now * force))
        self.pub_mu.publish(self.encode_vector(t_ns, mu_now))
        self.pub_motor.publish(self.encode_vector(t_ns, float(x[4]), voltage, energy))
        if self.pub_supply is not None:
            self.pub_supply.publish(self.encode_vector(
                t_ns, self.sim.supply_voltage_V, self.params.motor_current_limit_A))
        self.counts['published'] += 1          # samples on each of the four plant topics
        if self.pub_clock is not None and (t_ns == 0 or t_ns >= self.next_clock_ns):
            self.pub_clock.publish(cdr.encode_clock(t_ns))
            self.next_clock_ns = t_ns + int(round(self.cfg.clock_period_s * 1e9))

    def step(self, driver_now_s: float) -> Any:
        """One period: the driver decides the voltage from the encoder, the model steps."""
        theta, omega = self.sim.measurement()
        d = self.driver.step(driver_now_s, theta, omega)
        if d.entered_failsafe:
            self.set_state('command', Level.ERROR,
                           f'no valid command for {d.command_age_s * 1e3:.1f} ms (timeout '
                           f'{self.driver.config.command_timeout_s * 1e3:g} ms): fail-safe, '
                           f'releasing from {theta:.1f} rad')
        elif d.left_failsafe:
            self.resolve_state('command', 'commands resumed: fail-safe left, commands applied '
                               'again')
        if d.mode is DriverMode.FAILSAFE:
            self.counts['failsafe_periods'] += 1
        self.counts['failsafe_entries'] = self.driver.failsafe_entries
        if d.guarded:
            self.event('guard', Level.WARN, f'over-force guard limited the command at '
                       f'{theta:.1f} rad (guard {self.driver.guard_angle_rad:.1f} rad)',
                       'guarded_periods')
        if d.clipped:
            self.event('clipped', Level.WARN, f'command clipped to +-{self.driver.u_max:g} V',
                       'clipped_commands')
        sample = self.sim.step(d.voltage_V, self.dt)
        self.step_index += 1
        # k * dt exactly (not accumulated), as the offline runner does.
        self.sim.t_s = self.step_index * self.dt
        self.counts['steps'] += 1
        return sample

    def _peers_ready(self) -> bool:
        return (self.pub_encoder.get_subscription_count() > 0
                and self.sub_voltage.get_publisher_count() > 0)

    def wait_for_start(self) -> bool:
        from ewb_plant.discretize import warm_up
        warm_up()
        ready_since = None
        while running():
            if self.started:
                return True
            if self.cfg.autostart and self._peers_ready():
                ready_since = ready_since or time.monotonic()
                # Let the rest of discovery settle before the first sample.
                if time.monotonic() - ready_since > 0.2:
                    self.started = True
            self.loop.spin_once(0.02)
        return False

    def serve(self) -> None:
        if not self.wait_for_start():
            return
        # Matching is one-sided in DDS: the subscribers may see us before we see them, and a
        # sample published in between is lost. Wait (bounded) for the encoder to be matched.
        deadline = time.monotonic() + 2.0
        while (self.pub_encoder.get_subscription_count() == 0 and time.monotonic() < deadline
               and running()):
            time.sleep(0.005)
        self.get_logger().info('simulation started')
        self.t_run_start = time.monotonic()
        self.enter_loop(self.mode == 'realtime')
        try:
            if self.mode == 'lockstep':
                self.run_lockstep()
            else:
                self.run_realtime()
        finally:
            self.end_of_run()

    def end_of_run(self) -> None:
        """In-band end of the stream (once): the controller reads the silence after it as the
        end of a run, not as a fault."""
        if not self.end_sent:
            self.end_sent = True
            self.pub_encoder.publish(cdr.encode_end_of_run(self.last_sample_ns, self.identity))

    def done(self) -> bool:
        return self.steps_total > 0 and self.step_index >= self.steps_total

    def finish(self) -> None:
        self.finished = True
        self.run_wall_s = time.monotonic() - self.t_run_start
        self.end_of_run()
        self._notify(('info', f'finished after {self.step_index} steps'), True)

    def run_lockstep(self) -> None:
        self.publish_sample(0, math.nan, 0.0, 0.0)
        in_sync = True
        while running() and not self.finished:
            t_ns = self.step_index * self.dt_ns
            wait = self.cfg.lockstep_timeout_s if in_sync else self.dt
            start = last_clock = time.monotonic()
            while self.answered_ns != t_ns and running():
                now = time.monotonic()
                if now - start >= wait:
                    break
                if self.pub_clock is not None and now - last_clock > 0.05:
                    # /clock readers are best effort: say the time again while waiting.
                    self.pub_clock.publish(cdr.encode_clock(t_ns))
                    last_clock = now
                self.loop.spin_once(min(0.05, wait - (now - start)))
            if not running():
                return
            answered = self.answered_ns == t_ns
            if not answered and in_sync:
                self.event('lockstep', Level.WARN,
                           f'no answer to the sample at {t_ns * 1e-9:.3f} s within '
                           f'{self.cfg.lockstep_timeout_s:g} s: stepping on without one')
            in_sync = answered
            if not answered:
                self.counts['late'] += 1
            sample = self.step(t_ns * 1e-9)
            self.publish_sample(self.step_index * self.dt_ns, sample.pad_mu,
                                sample.voltage_applied_V, sample.step_energy_J)
            if self.done():
                self.finish()

    def _report_overrun(self, late_s: float, deadline: float) -> None:
        """Where a long overrun went: the last wait (inside DDS/rcl) or the handlers after it."""
        entered, woke, returned = self.loop.last_spin
        self.counts['long_overruns'] = self.counts.get('long_overruns', 0) + 1
        self._notify(('warn', f'loop {late_s * 1e3:.1f} ms late: last wait asked '
                      f'{(deadline - entered) * 1e3:.1f} ms, woke {(woke - deadline) * 1e3:+.1f} '
                      f'ms from the deadline, handlers {(returned - woke) * 1e3:.1f} ms, since '
                      f'then {(time.monotonic() - returned) * 1e3:.1f} ms'), False)

    def run_realtime(self) -> None:
        clock = self.get_clock()
        t_start = time.monotonic()
        self.publish_sample(clock.now().nanoseconds, math.nan, 0.0, 0.0)
        while running() and not self.finished:
            deadline = t_start + (self.step_index + 1) * self.dt
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.loop.spin_once(remaining)
                if not running():
                    return
            late_s = time.monotonic() - deadline
            if late_s > OVERRUN_REPORT_S:
                self._report_overrun(late_s, deadline)
            # Late: take what arrived meanwhile before judging the commands.
            self.loop.spin_once(0.0)
            behind = int((time.monotonic() - deadline) / self.dt)
            if behind > MAX_CATCH_UP:
                # Far behind (the process was stopped or starved): do not replay the gap.
                self.event('schedule', Level.WARN, f'the simulation fell {behind * self.dt:.3f}'
                           f' s behind the wall clock: {behind - MAX_CATCH_UP} periods skipped')
                self.counts['skipped_periods'] = self.counts.get('skipped_periods', 0) + \
                    behind - MAX_CATCH_UP
                t_start += (behind - MAX_CATCH_UP) * self.dt
                behind = MAX_CATCH_UP
            if self.answered_ns != self.last_sample_ns:
                self.counts['late'] += 1
            self.counts['overrun_steps'] += behind
            run = self.loop.clock
            for i in range(behind + 1):
                # The driver's clock is the loop's without this process' own stalls (a sample
                # not published cannot be answered: ewb_runtime.run_clock), and it stops a
                # period after the last published sample: while the simulation itself is late
                # no sample reaches the controller, so no answer can come - that is the
                # simulator's overrun, not a lost command. A stall excused after the sample
                # was stamped would set it back: it never goes back (the fail-safe's release
                # ramp runs on it).
                now = min(run.at(deadline + i * self.dt), self.published_at_run + self.dt)
                self.driver_now = max(self.driver_now, now)
                sample = self.step(self.driver_now)
            self.publish_sample(clock.now().nanoseconds, sample.pad_mu,
                                sample.voltage_applied_V, sample.step_energy_J)
            if self.done():
                self.finish()


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(PlantNode, args)


if __name__ == '__main__':
    main()
