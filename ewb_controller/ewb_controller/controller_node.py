"""Controller node (``ewb-controller``; ``ros2 run ewb_controller controller``).

Answers every encoder sample with a motor voltage stamped like that sample, plus the mu
estimate and the encoder-only clamp/brake force estimates. The law is one of the core's
(:mod:`ewb_controller.factory`); this node only converts messages, parameters and time.

In lockstep mode a sample at t_k is answered once a demand stamped t_k or later has arrived, so
the run is deterministic. In realtime mode the newest demand is used.

Bad demands (non-finite, negative, above ``max_clamp_force_N``) are dropped, logged and reported
on /diagnostics; the last valid demand stays in force.

Encoder silence longer than ``encoder_timeout_s``: ERROR on /diagnostics, adaptation held (no
integration on stale data), and one command is sent: the equilibrium voltage that holds the last
measured motor angle under the current model, ``u = q_hat * theta / r`` (saturated). Why not zero
volts: above tan(alpha) the wedge self-locks (q < 0), so an unpowered motor is pulled further in
and the clamp force runs away to wheel lock; below it zero volts releases the brake abruptly.
Holding the equilibrium asks for no change of clamp force either way and leaves the decision to
the vehicle level, which sees the ERROR. Recovery is automatic when samples resume.
"""

from __future__ import annotations

import bisect
import math
import time
from typing import Any

import rclpy
from rclpy.clock import Clock as NodeClock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import Measurement
from ewb_controller.factory import make_controller
from ewb_msgs_py import interface as ifc
from ewb_msgs_py.runtime import (ERROR, OK, WARN, ParamSpec, TakeLoop, declare_parameters,
                                 diagnostic_array, request_realtime_priority,
                                 run_node_process, running)
from ewb_plant.params import load_params

NODE_CONTROLLERS = ('asmc', 'smc', 'pi')

PARAMS = (
    ParamSpec('params_file', '', 'EWB parameter YAML (design values mu_c, eta_c, U_max); empty '
              'for the shipped nominal set.', read_only=True),
    ParamSpec('controller', 'asmc', 'Control law. full-smc needs the full state at ~50 kHz and '
              'is offline only (ewb-sim).', read_only=True, choices=NODE_CONTROLLERS),
    ParamSpec('estimator', 'taylor', 'mu estimator.', read_only=True,
              choices=('taylor', 'exact')),
    ParamSpec('reference', 'modified', 'Reference shaping of the demand.', read_only=True,
              choices=('step', 'modified')),
    ParamSpec('rise_time_s', 0.2, 'Duration of the modified reference transition, s.',
              read_only=True, range=(0.001, 10.0)),
    ParamSpec('mode', 'lockstep', 'lockstep or realtime (see the module docstring).',
              read_only=True, choices=('lockstep', 'realtime')),
    ParamSpec('lambda_per_s', 80.0, 'Sliding-surface bandwidth lambda (eq 42), 1/s.',
              range=(1.0, 1000.0)),
    ParamSpec('adaptation_gain', 10.0, 'Adaptation gain epsilon (eq 50).', range=(0.0, 1000.0)),
    ParamSpec('boundary_layer_ratio', 600.0, 'phi = k / ratio, boundary layer of sat(s/phi).',
              range=(1.0, 10000.0)),
    ParamSpec('pad_mu_min', 0.0, 'Lower bound of the mu estimate.', range=(0.0, 2.0)),
    ParamSpec('pad_mu_max', 1.0, 'Upper bound of the mu estimate.', range=(0.0, 2.0)),
    ParamSpec('max_clamp_force_N', 60000.0, 'Demands above this are refused, N.',
              range=(1.0, 1.0e6)),
    ParamSpec('encoder_timeout_s', 0.05, 'Encoder silence longer than this is an ERROR, s.',
              range=(0.001, 60.0)),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the loop thread in realtime mode '
              '(0: normal scheduling; needs root or CAP_SYS_NICE).', read_only=True,
              range=(0, 99)),
)


_RUNTIME_GAINS = ('lambda_per_s', 'adaptation_gain', 'boundary_layer_ratio', 'pad_mu_min',
                  'pad_mu_max')


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_controller')
        self.values = declare_parameters(self, PARAMS, self._validate, self._apply)
        v = self.values
        self.params = load_params(v['params_file'] or None)
        self.law = make_controller(v['controller'], self.params, estimator=v['estimator'],
                                   reference=v['reference'], smc=self._smc_config(v))
        self.mode = v['mode']
        self.pending_config: SMCConfig | None = None
        # published_voltage: messages sent on /ewb/motor_voltage (answers, holds), for loss
        # checks against a recording; every answer also sends one message on each estimate topic.
        self.counts = {'answered': 0, 'refused_demand': 0, 'refused_encoder': 0,
                       'timeouts': 0, 'published_voltage': 0}
        self.demand_N = 0.0
        self.demands: list[tuple[int, float]] = []        # (stamp ns, value), lockstep
        self.demand_seen_ns = -1
        self.force_N = math.nan
        self.force_seen_ns = -1
        self.forces: list[tuple[int, float]] = []
        self.silent = False
        self.last_theta = 0.0
        self.last_output = None
        self.last_problem = ''
        self.io = rclpy.create_node('ewb_controller_io', context=self.context,
                                    start_parameter_services=False)
        q = ifc.CONTROL_QOS
        self.pub_voltage = self.io.create_publisher(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE, q)
        self.pub_mu = self.io.create_publisher(ifc.Vector3Stamped, ifc.PAD_MU_ESTIMATE, q)
        self.pub_force = self.io.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE_ESTIMATE, q)
        subs = [
            self.io.create_subscription(ifc.JointState, ifc.ENCODER, lambda _: None, q),
            self.io.create_subscription(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND,
                                        lambda _: None, ifc.LATCHED_QOS),
        ]
        self.needs_force = 'clamp_force' in self.law.needs
        if self.needs_force:
            # The PI baseline's force sensor; the encoder-only laws never subscribe to it.
            subs.append(self.io.create_subscription(ifc.WrenchStamped, ifc.CLAMP_FORCE,
                                                    lambda _: None, q))
        self.loop = TakeLoop(self.io, subs)
        self.pub_diag = self.create_publisher(ifc.DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        # Wall-clock (steady) timer: diagnostics must flow even while sim time stands still.
        self.create_timer(1.0, self.publish_diagnostics,
                          clock=NodeClock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'EWB controller: {self.law.name}, {self.mode}, '
                               f'estimator={v["estimator"]}, reference={v["reference"]}')

    # -- parameters ---------------------------------------------------------------------------
    @staticmethod
    def _smc_config(v: dict) -> SMCConfig:
        return SMCConfig(lambda_per_s=v['lambda_per_s'], adaptation_gain=v['adaptation_gain'],
                         boundary_layer_ratio=v['boundary_layer_ratio'],
                         pad_mu_min=v['pad_mu_min'], pad_mu_max=v['pad_mu_max'],
                         estimator=v['estimator'], reference=v['reference'],
                         rise_time_s=v['rise_time_s'])

    def _validate(self, v: dict) -> None:
        if v['pad_mu_min'] >= v['pad_mu_max']:
            raise ValueError(f'pad_mu_min={v["pad_mu_min"]!r} must be below '
                             f'pad_mu_max={v["pad_mu_max"]!r}')
        self._smc_config(v)   # the core's own checks

    def _apply(self, values: dict, changed: dict) -> None:
        self.values.update(changed)
        if any(k in changed for k in _RUNTIME_GAINS) and isinstance(self.law, ReducedSMC):
            # Swapped in by the loop thread between two periods, keeping the adapted q-hat.
            self.pending_config = self._smc_config(values)
        self.get_logger().info(f'parameters changed: {changed}')

    def _swap_config(self) -> None:
        cfg, self.pending_config = self.pending_config, None
        self.law = self.law.reconfigure(cfg)

    # -- diagnostics --------------------------------------------------------------------------
    def publish_diagnostics(self, level: int | None = None, message: str = '',
                            **extra: Any) -> None:
        if level is None:
            if self.silent:
                level, message = ERROR, 'encoder silent: holding equilibrium voltage'
            elif self.last_problem:
                level, message = WARN, self.last_problem
            else:
                level, message = OK, 'tracking'
        out = self.last_output
        values = dict(self.counts, published_estimates=self.counts['answered'])
        values.update(controller=self.law.name, mode=self.mode, demand_N=self.demand_N,
                      pad_mu_hat=out.pad_mu_hat if out else math.nan,
                      voltage_V=out.voltage_V if out else 0.0, **extra)
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(),
                                               'ewb_controller', 'ewb_corner_module', level,
                                               message, values))

    def warn(self, key: str, reason: str) -> None:
        self.counts[key] += 1
        self.last_problem = reason
        self.get_logger().warn(reason, throttle_duration_sec=1.0)
        self.publish_diagnostics(WARN, reason)

    # -- inputs -------------------------------------------------------------------------------
    def on_demand(self, msg) -> None:
        t_ns = ifc.stamp_to_ns(msg.header.stamp)
        value = msg.wrench.force.z
        # The stamp still counts as progress of the demand stream in lockstep.
        self.demand_seen_ns = max(self.demand_seen_ns, t_ns)
        limit = self.values['max_clamp_force_N']
        if not math.isfinite(value) or value < 0.0 or value > limit:
            self.warn('refused_demand',
                      f'refused clamp_force_demand={value!r} N at {t_ns * 1e-9:.6f} s: must be '
                      f'finite and in [0, {limit:g}]; {self.demand_N:g} N stays in force')
            return
        if self.mode == 'lockstep':
            self.demands.append((t_ns, float(value)))
        else:
            self.demand_N = float(value)

    def on_force(self, msg) -> None:
        t_ns = ifc.stamp_to_ns(msg.header.stamp)
        self.force_seen_ns = max(self.force_seen_ns, t_ns)
        if math.isfinite(msg.wrench.force.z):
            if self.mode == 'lockstep':
                self.forces.append((t_ns, msg.wrench.force.z))
            else:
                self.force_N = msg.wrench.force.z

    @staticmethod
    def _at(series: list[tuple[int, float]], t_ns: int, default: float) -> float:
        i = bisect.bisect_right(series, (t_ns, math.inf)) - 1
        if i < 0:
            return default
        value = series[i][1]
        del series[:i]          # older samples can no longer be asked for
        return value

    def ready(self, t_ns: int) -> bool:
        if self.mode != 'lockstep':
            return True
        return self.demand_seen_ns >= t_ns and (not self.needs_force
                                                or self.force_seen_ns >= t_ns)

    def answer(self, msg) -> None:
        t_ns = ifc.stamp_to_ns(msg.header.stamp)
        if len(msg.position) < 1 or len(msg.velocity) < 1:
            self.warn('refused_encoder', 'refused encoder sample without position/velocity')
            return
        theta, omega = msg.position[0], msg.velocity[0]
        if not (math.isfinite(theta) and math.isfinite(omega)):
            self.warn('refused_encoder', f'refused encoder sample theta={theta!r}, '
                      f'omega={omega!r}: not finite')
            return
        if self.pending_config is not None:
            self._swap_config()
        if self.mode == 'lockstep':
            self.demand_N = self._at(self.demands, t_ns, self.demand_N)
            if self.needs_force:
                self.force_N = self._at(self.forces, t_ns, self.force_N)
        out = self.law.update(t_ns * 1e-9, Measurement(theta, omega, clamp_force_N=self.force_N),
                              self.demand_N)
        if not ifc.all_finite(out.voltage_V, out.pad_mu_hat, out.clamp_force_hat_N,
                              out.brake_force_hat_N):
            # Never publish a non-finite number: answer with the hold command instead.
            self.warn('refused_encoder', 'control law produced a non-finite output')
            self.last_theta = theta
            self.publish_voltage(t_ns, self.hold_command())
            return
        self.last_theta = theta
        self.last_output = out
        self.counts['answered'] += 1
        self.publish_voltage(t_ns, out.voltage_V)
        s = out.sliding_variable if math.isfinite(out.sliding_variable) else 0.0
        q_hat = getattr(self.law, 'q_hat', 0.0)
        self.pub_mu.publish(ifc.scalar_msg(t_ns, out.pad_mu_hat, q_hat, s))
        self.pub_force.publish(ifc.wrench_msg(t_ns, out.clamp_force_hat_N, out.brake_force_hat_N))

    def publish_voltage(self, t_ns: int, voltage_V: float) -> None:
        self.pub_voltage.publish(ifc.scalar_msg(t_ns, voltage_V))
        self.counts['published_voltage'] += 1

    def hold_command(self) -> float:
        if isinstance(self.law, ReducedSMC):
            return self.law.hold_voltage(self.last_theta)
        return self.last_output.voltage_V if self.last_output else 0.0

    def run(self) -> None:
        try:
            self.serve()
        finally:
            # The last word: final counters for whoever checks a recording against them.
            self.publish_diagnostics(OK, 'stopped')
            self.pub_diag.wait_for_all_acked(Duration(seconds=1.0))

    def serve(self) -> None:
        if self.mode == 'realtime':
            request_realtime_priority(self, self.values['realtime_priority'])
        pending = []            # encoder samples waiting for their demand (lockstep)
        last_encoder = time.monotonic()
        while running():
            timeout = self.values['encoder_timeout_s']
            if self.silent or self.counts['answered'] == 0:
                # Nothing to time out on: never a zero wait, which at SCHED_FIFO would be a
                # busy spin starving this process's own DDS threads (seen: 0.65 s stalls).
                wait = 0.1
            else:
                wait = min(0.1, max(0.0, last_encoder + timeout - time.monotonic()))
            try:
                taken = self.loop.take(wait)
            except Exception:  # noqa: BLE001 - context shut down while waiting
                if running():
                    raise
                return
            for index, msg in taken:
                if index == 0:
                    last_encoder = time.monotonic()
                    if self.silent:
                        self.silent = False
                        self.get_logger().info('encoder samples resumed')
                        self.publish_diagnostics(OK, 'encoder samples resumed')
                    pending.append(msg)
                elif index == 1:
                    self.on_demand(msg)
                else:
                    self.on_force(msg)
            if self.mode == 'realtime' and len(pending) > 1:
                # Only the newest sample is worth answering; older ones are already stale.
                skipped = self.counts.get('skipped_stale', 0) + len(pending) - 1
                self.counts['skipped_stale'] = skipped
                del pending[:-1]
            while pending and self.ready(ifc.stamp_to_ns(pending[0].header.stamp)):
                self.answer(pending.pop(0))
            silent_for_s = time.monotonic() - last_encoder
            if not self.silent and self.counts['answered'] > 0 and silent_for_s > timeout:
                self.silent = True
                self.counts['timeouts'] += 1
                u = self.hold_command()
                self.publish_voltage(self.get_clock().now().nanoseconds, u)
                msg = (f'encoder silent for more than {timeout:g} s: adaptation held, '
                       f'holding {u:.3f} V')
                # Diagnostics first: the log line costs time the monitor should not wait for.
                self.publish_diagnostics(ERROR, msg, silent_for_s=silent_for_s)
                self.get_logger().error(msg)


def main(args=None) -> None:
    run_node_process(ControllerNode, args)


if __name__ == '__main__':
    main()
