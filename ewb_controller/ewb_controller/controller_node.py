"""Controller node (``ewb-controller``; ``ros2 run ewb_controller controller``).

Answers every encoder sample with a motor voltage stamped like that sample, plus the mu
estimate and the encoder-only clamp/brake force estimates. The law is one of the core's
(:mod:`ewb_controller.factory`); this node converts messages, parameters and time, and guards
its inputs:

* **one writer each**: encoder and force samples only from ``encoder_source``, demands only from
  ``demand_source`` (by the samples' source tag; a second writer on the graph is an ERROR naming
  both, its samples are dropped and counted);
* **stamps validated**: a sample whose stamp repeats, goes backwards, jumps implausibly, is off
  the period grid (lockstep) or outside a window around this node's clock (realtime) is refused;
  the law's period is the configured one;
* **plausible values**: an angle or rate outside the actuator's physical range, a non-finite
  value, a demand outside ``[0, max_clamp_force_N]`` is refused like NaN;
* **silence counts from the last valid sample**: encoder silence longer than
  ``encoder_timeout_s`` is an ERROR, adaptation is held and no command is sent - without
  answers the plant's driver releases the brake after its own command timeout (the controller
  cannot hold a stale command); a demand older than ``demand_timeout_s`` is an ERROR while it
  lasts and the demand policy of :mod:`ewb_controller.inputs` applies (hold, then ramp to the
  safe demand).

In lockstep mode a sample at t_k is answered once a demand stamped t_k or later has arrived
(:class:`~ewb_controller.inputs.InputAligner`), so the run is deterministic. In realtime mode the
newest demand is used and only the newest encoder sample is answered.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from typing import Any

from ewb_controller.asmc import SMCConfig
from ewb_controller.base import Controller, Measurement, NEEDS_CLAMP_FORCE
from ewb_controller.factory import make_controller
from ewb_controller.inputs import DemandPolicy, DemandState, DemandWatch, InputAligner
from ewb_controller.pi_baseline import PIConfig
from ewb_msgs_py import cdr, interface as ifc
from ewb_plant.model import measurement_limits
from ewb_plant.params import load_params
from ewb_runtime.guards import SourceGate, StampGate, in_range
from ewb_runtime.node import EwbNode, Level, resolve_name
from ewb_runtime.parameters import ParamSpec, config_from_values, param, specs_of
from ewb_runtime.process import running

__all__ = ['ControllerConfig', 'ControllerNode', 'main', 'NODE_CONTROLLERS']

#: Laws the node runs (full-smc needs the full state at ~50 kHz: offline only, ewb-sim).
NODE_CONTROLLERS = ('asmc', 'smc', 'pi')


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    params_file: str = dataclasses.field(default='', metadata=param(
        'EWB parameter YAML (design values mu_c, eta_c, U_max, max clamp force); empty for '
        'the shipped nominal set.'))
    controller: str = dataclasses.field(default='asmc', metadata=param(
        'Control law. full-smc needs the full state at ~50 kHz and is offline only (ewb-sim).',
        choices=NODE_CONTROLLERS))
    mode: str = dataclasses.field(default='lockstep', metadata=param(
        'lockstep or realtime (see the module docstring).', choices=ifc.MODES))
    rate_hz: float = dataclasses.field(default=1000.0, metadata=param(
        "Control rate, Hz: the law's period, and the stamp grid in lockstep.",
        range=(1.0, 100000.0)))
    encoder_timeout_s: float = dataclasses.field(default=0.05, metadata=param(
        'Realtime: encoder silence (since the last valid sample) longer than this is an '
        'ERROR, s.', range=(0.001, 60.0), runtime=True))
    encoder_source: str = dataclasses.field(default='ewb_plant', metadata=param(
        'Node whose encoder (and force) samples are used (relative: in this namespace); empty '
        'binds the first writer.'))
    demand_source: str = dataclasses.field(default='ewb_demand', metadata=param(
        'Node whose demands are used (relative: in this namespace); empty binds the first '
        'writer.'))
    stamp_tolerance_s: float = dataclasses.field(default=0.005, metadata=param(
        "Realtime: how far a stamp may lead this node's clock (clock offset between hosts), "
        's.', range=(0.0, 10.0)))
    stamp_window_s: float = dataclasses.field(default=1.0, metadata=param(
        'Realtime: a sample stamped further in the past than this is implausible and '
        'refused, s (the newest sample is answered however late it arrives).',
        range=(0.001, 3600.0)))
    supply_measurement: bool = dataclasses.field(default=False, metadata=param(
        'Saturate at the supply voltage the plant measures (ewb/supply_voltage) instead of '
        'U_max; for a plant with a supply model.'))
    lockstep_timeout_s: float = dataclasses.field(default=2.0, metadata=param(
        "Lockstep: wall time to wait for a sample's demand, or for the next sample, before it "
        'counts as missing, s.', range=(0.001, 3600.0)))


_GAIN_FIELDS = ('lambda_per_s', 'adaptation_gain', 'boundary_layer_ratio', 'pad_mu_min',
                'pad_mu_max')


class ControllerNode(EwbNode):
    @classmethod
    def parameter_specs(cls) -> list[ParamSpec]:
        return [*specs_of(ControllerConfig),
                *specs_of(DemandPolicy, runtime=('demand_timeout_s', 'demand_hold_s')),
                *specs_of(SMCConfig), *specs_of(PIConfig)]

    def __init__(self) -> None:
        super().__init__('ewb_controller', self.parameter_specs())
        v = self.values
        self.cfg: ControllerConfig = config_from_values(ControllerConfig, v)
        self.params = self._params
        self.period_s = 1.0 / self.cfg.rate_hz
        self.period_ns = int(round(self.period_s * 1e9))
        smc = config_from_values(SMCConfig, v)
        self.law: Controller = make_controller(
            self.cfg.controller, self.params, period_s=self.period_s, estimator=smc.estimator,
            reference=smc.reference, smc=smc, pi=config_from_values(PIConfig, v))
        self.mode = self.cfg.mode
        self.lockstep = self.mode == 'lockstep'
        self.pending_config: Any = None
        self.max_force_N = self.params.max_clamp_force_N
        self.theta_max, self.omega_max = measurement_limits(self.params)
        for key in ('answered', 'published_voltage', 'refused_encoder', 'foreign_encoder',
                    'refused_demand', 'foreign_demand', 'encoder_timeouts', 'demand_timeouts',
                    'skipped_stale', 'saturated_periods', 'refused_force'):
            self.counts[key] = 0
        ns = self.get_namespace()
        self.encoder_gate = SourceGate(resolve_name(self.cfg.encoder_source, ns), 'encoder')
        self.demand_gate = SourceGate(resolve_name(self.cfg.demand_source, ns), 'demand')
        self.force_gate = SourceGate(resolve_name(self.cfg.encoder_source, ns), 'clamp_force')
        if self.lockstep:
            self.encoder_stamps = StampGate('encoder sample', self.period_ns,
                                            100 * self.period_ns, on_grid=True)
            self.demand_stamps = StampGate('demand', 0, 10**18, strictly_increasing=False,
                                           max_lead_ns=1_000_000_000)
        else:
            tol = int(self.cfg.stamp_tolerance_s * 1e9)
            window = int(self.cfg.stamp_window_s * 1e9)
            self.encoder_stamps = StampGate('encoder sample', self.period_ns, 10**18,
                                            max_age_ns=window, max_lead_ns=tol)
            self.demand_stamps = StampGate('demand', 0, 10**18, strictly_increasing=False,
                                           max_lead_ns=tol, max_age_ns=window)
        self.force_stamps = StampGate('clamp_force', 0, 10**18, strictly_increasing=False)
        self.supply_stamps = StampGate('supply_voltage', 0, 10**18, strictly_increasing=False)
        self.needs_force = NEEDS_CLAMP_FORCE in self.law.needs
        self.needs_supply = self.cfg.supply_measurement
        aux = ('demand', *(('force',) if self.needs_force else ()),
               *(('supply',) if self.needs_supply else ()))
        self.aligner = InputAligner(aux)
        self.supply_V = math.nan
        self.watch = DemandWatch(config_from_values(DemandPolicy, v))
        self.force_N = math.nan
        self.pending: collections.deque[tuple[int, float, float, float]] = collections.deque(
            maxlen=10000)
        # The input timeouts run on the loop's clock, which stops while this process itself
        # could not run: a sample it could not take is no peer's silence (run_clock says why).
        self.run_clock = self.loop.clock
        self.last_valid_encoder = self.run_clock.now()
        self.silent = False
        self.plant_ended = False
        self.last_theta = 0.0
        self.last_encoder_ns = -1
        self.first_encoder_ns: int | None = None
        self.last_out: Any = None
        self.demand_state = DemandState.NONE
        self.demand_N = 0.0
        self.silent_for_s = 0.0

        self.encode_voltage = cdr.Vector3Writer(self.identity)
        self.encode_vector = cdr.Vector3Writer(self.identity)
        self.encode_wrench = cdr.WrenchWriter(ifc.PAD_FRAME)
        q = ifc.control_qos(self.lockstep)
        self.pub_voltage = self.create_publisher(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE, q)
        self.pub_mu = self.create_publisher(ifc.Vector3Stamped, ifc.PAD_MU_ESTIMATE, q)
        self.pub_force = self.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_ESTIMATE, q)
        sub_enc = self.subscribe_hot(ifc.JointState, ifc.ENCODER, q, self.on_encoder)
        # Lockstep: as deep as the player's writer. The player publishes its whole lookahead at
        # once at the start (and after a /clock jump): a reader 100 deep lost the oldest of 101
        # samples, the demand for t = 0 with them (four corners, lookahead 0.1 s).
        sub_dem = self.subscribe_hot(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                     ifc.demand_qos(self.lockstep), self.on_demand)
        watched = [(sub_enc.topic_name, self.encoder_gate, 'encoder_writers'),
                   (sub_dem.topic_name, self.demand_gate, 'demand_writers')]
        if self.needs_force:
            # The PI baseline's force sensor; the encoder-only laws never subscribe to it.
            sub = self.subscribe_hot(ifc.WrenchStamped, ifc.CLAMP_FORCE, q, self.on_force)
            watched.append((sub.topic_name, self.force_gate, 'force_writers'))
        if self.needs_supply:
            sub = self.subscribe_hot(ifc.Vector3Stamped, ifc.SUPPLY_VOLTAGE, q, self.on_supply)
            watched.append((sub.topic_name, self.force_gate, 'supply_writers'))
        self.watched = watched
        if self.lockstep:                # never in realtime: ewb_runtime.node.GRAPH_CHECK_NOTE
            self.create_timer(0.5, self.check_inputs, clock=self.steady)
        self.get_logger().info(f'EWB controller: {self.law.name}, {self.mode}, '
                               f'estimator={smc.estimator}, reference={smc.reference}')

    def check_inputs(self) -> None:
        """One writer per input topic (a second one is an ERROR naming both)."""
        for topic, gate, key in self.watched:
            self.check_writers(topic, gate.bound or gate.expected, key)

    # -- parameters -----------------------------------------------------------------------------
    def validate(self, v: dict[str, Any]) -> None:
        if not hasattr(self, '_params'):
            self._params = load_params(v['params_file'] or None)
        config_from_values(ControllerConfig, v)
        config_from_values(DemandPolicy, v)
        config_from_values(PIConfig, v)
        if v['pad_mu_min'] >= v['pad_mu_max']:
            raise ValueError(f'pad_mu_min={v["pad_mu_min"]!r} must be below '
                             f'pad_mu_max={v["pad_mu_max"]!r}')
        config_from_values(SMCConfig, v)          # the core's own checks

    def apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        if any(k in changed for k in _GAIN_FIELDS) and isinstance(self.law.config, SMCConfig):
            # Swapped in by the loop thread between two periods, keeping the law's state.
            self.pending_config = dataclasses.replace(
                self.law.config, **{k: values[k] for k in _GAIN_FIELDS})
        if 'demand_timeout_s' in changed or 'demand_hold_s' in changed:
            self.watch.policy = config_from_values(DemandPolicy, values)

    # -- diagnostics ----------------------------------------------------------------------------
    def ok_message(self) -> str:
        if self.plant_ended:
            return 'plant finished its run: idle'
        return 'tracking' if self.counts['answered'] else 'waiting for the encoder'

    def status_values(self) -> dict[str, Any]:
        out = self.last_out
        return {'controller': self.law.name, 'mode': self.mode, 'demand_N': self.demand_N,
                'demand_state': self.demand_state.value,
                'pad_mu_hat': out.pad_mu_hat if out else math.nan,
                'voltage_V': out.voltage_V if out else 0.0,
                'published_estimates': self.counts['answered'],
                'encoder_source': self.encoder_gate.bound or '',
                'demand_source': self.demand_gate.bound or '',
                **({'silent_for_s': self.silent_for_s} if self.silent else {})}

    # -- inputs (one handler each) --------------------------------------------------------------
    def _refuse(self, key: str, message: str) -> None:
        self.event(key, Level.WARN, message, key)

    def on_encoder(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, names, position, velocity = cdr.decode_encoder(data)
        except ValueError as exc:
            self._refuse('refused_encoder', f'refused a malformed encoder sample: {exc}')
            return
        why = self.encoder_gate.admit(source, info.get('publication_sequence_number'))
        if why:
            self.event('foreign_encoder', Level.ERROR, why, 'foreign_encoder')
            return
        if names == (cdr.END_OF_RUN,):
            self.plant_ended = True
            self.resolve_state('encoder', 'the plant ended its run: encoder silence is no '
                               'fault now')
            self.request_status()
            return
        if not position or not velocity:
            self._refuse('refused_encoder', 'refused an encoder sample without '
                         'position/velocity')
            return
        theta, omega = position[0], velocity[0]
        if not (in_range(theta, -self.theta_max, self.theta_max)
                and in_range(omega, -self.omega_max, self.omega_max)):
            self._refuse('refused_encoder', f'refused encoder sample theta={theta!r} rad, '
                         f"omega={omega!r} rad/s: not finite or outside the actuator's range "
                         f'(+-{self.theta_max:.0f} rad, +-{self.omega_max:.0f} rad/s)')
            return
        why = self.encoder_stamps.check(t_ns, None if self.lockstep else time.time_ns())
        if why:
            self._refuse('refused_encoder', why)
            return
        self.last_valid_encoder = self.run_clock.now()
        self.last_encoder_ns = t_ns
        self.plant_ended = False
        if self.silent:
            self.silent = False
            self.resolve_state('encoder', 'encoder samples resumed')
        self.pending.append((t_ns, theta, omega, self.last_valid_encoder))

    def on_demand(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, value, _ = cdr.decode_wrench(data)
        except ValueError as exc:
            self._refuse('refused_demand', f'refused a malformed demand: {exc}')
            return
        why = self.demand_gate.admit(source, info.get('publication_sequence_number'))
        if why:
            self.event('foreign_demand', Level.ERROR, why, 'foreign_demand')
            return
        if not (math.isfinite(value) and 0.0 <= value <= self.max_force_N):
            self._refuse('refused_demand',
                         f'refused clamp_force_demand={value!r} N at {t_ns * 1e-9:.6f} s: must '
                         f'be finite and in [0, {self.max_force_N:g}]; {self.demand_N:g} N '
                         'stays in force')
            return
        now = max(self.last_encoder_ns, 0) if self.lockstep else time.time_ns()
        why = self.demand_stamps.check(t_ns, now)
        if why:
            self._refuse('refused_demand', why)
            return
        if self.lockstep:
            self.aligner.add('demand', t_ns, float(value))
        else:
            self.watch.on_valid(float(value), self.run_clock.now())

    def on_force(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, value, _ = cdr.decode_wrench(data)
        except ValueError:
            self.count('refused_force')
            return
        if self.force_gate.admit(source, None) or not math.isfinite(value) \
                or self.force_stamps.check(t_ns):
            self.count('refused_force')
            return
        if self.lockstep:
            self.aligner.add('force', t_ns, value)
        else:
            self.force_N = value

    def on_supply(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, volts, _, _ = cdr.decode_vector3(data)
        except ValueError:
            self.count('refused_supply')
            return
        if self.force_gate.bound not in (None, source) or not (
                math.isfinite(volts) and volts >= 0.0) or self.supply_stamps.check(t_ns):
            self.count('refused_supply')
            return
        if self.lockstep:
            self.aligner.add('supply', t_ns, volts)
        else:
            self.supply_V = volts

    # -- answers --------------------------------------------------------------------------------
    def _demand_for(self, t_ns: int, aligned: bool) -> float:
        if self.lockstep:
            t_s = (t_ns // self.period_ns) * self.period_s
            if aligned:
                value = self.aligner.at('demand', t_ns)
                # NaN: nothing stamped at or before t_k arrived (the first samples lost): the
                # demand policy decides (none yet: 0 N; else stale), never a NaN into the law,
                # whose adaptation it would poison for the rest of the run.
                if math.isfinite(value):
                    self.watch.on_valid(value, t_s)
            value, state = self.watch.demand(t_s)
        else:
            value, state = self.watch.demand(self.run_clock.now())
        self.demand_N = value
        if state != self.demand_state:
            self._demand_state_changed(state)
        return value

    def _demand_state_changed(self, state: DemandState) -> None:
        self.demand_state = state
        p = self.watch.policy
        if state in (DemandState.HOLDING, DemandState.RAMPING, DemandState.SAFE):
            if state is DemandState.HOLDING:
                self.count('demand_timeouts')
            self.set_state('demand', Level.ERROR,
                           f'demand stale (no valid demand for more than '
                           f'{p.demand_timeout_s:g} s): {state.value} - {self.watch.value_N:g} N '
                           f'held {p.demand_hold_s:g} s, then ramped to {p.demand_safe_N:g} N '
                           f'at {p.demand_ramp_N_per_s:g} N/s')
        elif state is DemandState.FRESH:
            self.resolve_state('demand', 'valid demands resumed')

    def answer(self, t_ns: int, theta: float, omega: float, aligned: bool = True) -> None:
        if self.pending_config is not None:
            cfg, self.pending_config = self.pending_config, None
            self.law = self.law.reconfigure(cfg)
        if self.first_encoder_ns is None:
            self.first_encoder_ns = t_ns
        # Lockstep: t_k = k * period with k the sample's (validated, on-grid) index - the very
        # float the offline runner passes; t_ns * 1e-9 differs in the last bit, enough to flip
        # a quantised encoder count later on.
        t_s = (t_ns // self.period_ns) * self.period_s if self.lockstep \
            else (t_ns - self.first_encoder_ns) * 1e-9
        demand = self._demand_for(t_ns, aligned)
        if self.needs_force:
            self.force_N = self.aligner.at('force', t_ns) if self.lockstep else self.force_N
        if self.needs_supply and self.lockstep:
            self.supply_V = self.aligner.at('supply', t_ns)
        meas = Measurement(theta, omega, clamp_force_N=self.force_N,
                           supply_voltage_V=self.supply_V)
        if self.needs_force and not math.isfinite(self.force_N):
            out = None
        else:
            out = self.law.update(t_s, meas, demand)
        self.last_theta = theta
        if out is None or not ifc.all_finite(out.voltage_V, out.pad_mu_hat,
                                             out.clamp_force_hat_N, out.brake_force_hat_N):
            # Never publish a non-finite number: answer with the law's holding voltage.
            self.event('law', Level.WARN, 'control law produced no finite output: answered '
                       'with its holding voltage')
            self.publish_voltage(t_ns, self.law.hold_voltage(meas))
            return
        self.last_out = out
        self.publish_voltage(t_ns, out.voltage_V)
        self.counts['answered'] += 1
        if out.saturated:
            self.counts['saturated_periods'] += 1
        s = out.sliding_variable if math.isfinite(out.sliding_variable) else 0.0
        q_hat = out.q_hat if math.isfinite(out.q_hat) else 0.0
        self.pub_mu.publish(self.encode_vector(t_ns, out.pad_mu_hat, q_hat, s))
        self.pub_force.publish(self.encode_wrench(t_ns, out.clamp_force_hat_N,
                                                  out.brake_force_hat_N))

    def publish_voltage(self, t_ns: int, voltage_V: float) -> None:
        self.pub_voltage.publish(self.encode_voltage(t_ns, voltage_V))
        self.counts['published_voltage'] += 1

    # -- the loop -------------------------------------------------------------------------------
    def serve(self) -> None:
        self.enter_loop(not self.lockstep)
        while running():
            self.loop.spin_once(self._wait_s())
            if not running():
                return
            self._answer_pending()
            self._check_silence()
            if not self.lockstep and self.counts['answered'] and not self.plant_ended:
                self._demand_for(self.last_encoder_ns, True)

    def _wait_s(self) -> float:
        if self.silent or self.plant_ended or self.counts['answered'] == 0:
            # Nothing to time out on: never a zero wait, which at SCHED_FIFO would be a busy
            # spin starving this process's own DDS threads (seen: 0.65 s stalls).
            return 0.1
        timeout = self._encoder_timeout()
        return min(0.01, max(0.0, self.last_valid_encoder + timeout - self.run_clock.now()))

    def _encoder_timeout(self) -> float:
        return self.cfg.lockstep_timeout_s if self.lockstep else self.values['encoder_timeout_s']

    def _answer_pending(self) -> None:
        pending = self.pending
        if not self.lockstep:
            if len(pending) > 1:
                # Only the newest sample is worth answering; older ones are already stale.
                self.counts['skipped_stale'] += len(pending) - 1
                while len(pending) > 1:
                    pending.popleft()
            if pending:
                t_ns, theta, omega, _ = pending.popleft()
                self.answer(t_ns, theta, omega)
            return
        while pending:
            t_ns, theta, omega, arrived = pending[0]
            if self.aligner.ready(t_ns):
                pending.popleft()
                self.answer(t_ns, theta, omega)
            elif self.run_clock.now() - arrived > self.cfg.lockstep_timeout_s:
                # The demand (or force) for t_k never came: answer under the stale policy.
                pending.popleft()
                self.answer(t_ns, theta, omega, aligned=False)
            else:
                return

    def _check_silence(self) -> None:
        if self.silent or self.plant_ended or self.counts['answered'] == 0 or self.pending:
            return
        silent_for = self.run_clock.now() - self.last_valid_encoder
        timeout = self._encoder_timeout()
        if silent_for > timeout:
            self.silent = True
            self.counts['encoder_timeouts'] += 1
            hold = self.law.hold_voltage(Measurement(self.last_theta, 0.0))
            if not self.lockstep:
                # A restarted plant starts a new stamp sequence and a new DDS sequence.
                self.encoder_stamps.restart()
                self.encoder_gate.restart()
            self.silent_for_s = silent_for
            # Diagnostics first (set_state publishes): the monitor should not wait for logs.
            self.set_state('encoder', Level.ERROR,
                           f'encoder silent for {silent_for * 1e3:.1f} ms (timeout '
                           f'{timeout * 1e3:g} ms): adaptation held, no command sent (the '
                           f'driver releases); equilibrium would be {hold:.3f} V')


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(ControllerNode, args)


if __name__ == '__main__':
    main()
