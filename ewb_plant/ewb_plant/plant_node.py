"""Plant node: the full-model EWB simulator on ROS 2 (``ewb-plant``; ``ros2 run ewb_plant plant``).

Modes
-----
lockstep
    Deterministic, faster than real time: the plant publishes the sample at t_k (encoder,
    ground truth, ``/clock``), then advances exactly one control period when the voltage command
    stamped t_k arrives. Commands with another stamp are ignored (counted).
realtime
    The plant steps on a wall-clock schedule at ``rate_hz`` with the newest voltage received
    (zero-order hold); a period whose command for the previous sample had not arrived in time is
    counted as late.

The simulation starts when ``autostart`` finds a controller (an encoder subscriber and a voltage
publisher), or when the ``~/start`` service (std_srvs/Trigger) is called.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import rclpy
from rclpy.clock import Clock as NodeClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from ewb_msgs_py import interface as ifc
from ewb_msgs_py.runtime import (OK, WARN, ParamSpec, TakeLoop, declare_parameters,
                                 diagnostic_array, request_realtime_priority,
                                 run_node_process, running)
from ewb_plant.friction import parse_mu_profile
from ewb_plant.params import ParameterError, check_pad_mu, load_params
from ewb_plant.simulator import EWBSimulator

PARAMS = (
    ParamSpec('params_file', '', 'EWB parameter YAML; empty for the shipped nominal set.',
              read_only=True),
    ParamSpec('pad_mu', '0.35', 'Plant pad friction mu_p: a number, sine:MEAN,AMP,HZ, '
              'step:BEFORE,AFTER,T_S or csv:PATH. Changeable at runtime.',
              number_or_string=True),
    ParamSpec('screw_efficiency', 0.65, 'Plant screw efficiency eta_p. Changeable at runtime.',
              range=(0.01, 1.0)),
    ParamSpec('rate_hz', 1000.0, 'Control rate: one plant step per period, Hz.',
              read_only=True, range=(1.0, 100000.0)),
    ParamSpec('mode', 'lockstep', 'lockstep (deterministic, publishes /clock) or realtime.',
              read_only=True, choices=('lockstep', 'realtime')),
    ParamSpec('duration_s', 0.0, 'Stop stepping after this much simulated time; 0 runs on.',
              read_only=True, range=(0.0, 1.0e6)),
    ParamSpec('clock_period_s', 0.005, 'Lockstep: /clock is published every this much simulated '
              'time (each tick wakes every sim-time node; nothing needs it every period).',
              read_only=True, range=(0.0, 1.0)),
    ParamSpec('autostart', True, 'Start once a controller is connected; otherwise wait for '
              'the ~/start service.', read_only=True),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the loop thread in realtime mode '
              '(0: normal scheduling; needs root or CAP_SYS_NICE).', read_only=True,
              range=(0, 99)),
)



class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_plant')
        self._lock = threading.Lock()
        self.values = declare_parameters(self, PARAMS, self._validate, self._apply)
        self.params = load_params(self.values['params_file'] or None)
        self.sim = EWBSimulator(self.params, parse_mu_profile(self.values['pad_mu']),
                                self.values['screw_efficiency'])
        self.mode = self.values['mode']
        self.dt = 1.0 / self.values['rate_hz']
        self.dt_ns = int(round(self.dt * 1e9))
        self.steps_total = int(round(self.values['duration_s'] / self.dt))
        self.step_index = 0
        self.counts = {'steps': 0, 'published': 0, 'refused_voltage': 0, 'stale_voltage': 0,
                       'late': 0, 'overrun_steps': 0}
        self.started = threading.Event()
        self.finished = False
        self.t_run_start = 0.0
        self.next_clock_ns = 0
        self.round_trips_s: list[float] = []     # realtime: encoder published -> command in
        self.last_problem = ''
        # The hot path lives on an executor-free node (see ewb_msgs_py.runtime).
        self.io = rclpy.create_node('ewb_plant_io', context=self.context,
                                    start_parameter_services=False)
        q = ifc.CONTROL_QOS
        self.pub_encoder = self.io.create_publisher(ifc.JointState, ifc.ENCODER, q)
        self.pub_force = self.io.create_publisher(ifc.WrenchStamped, ifc.CLAMP_FORCE, q)
        self.pub_mu = self.io.create_publisher(ifc.Vector3Stamped, ifc.PAD_MU, q)
        self.pub_motor = self.io.create_publisher(ifc.Vector3Stamped, ifc.PLANT_MOTOR, q)
        self.pub_clock = (self.io.create_publisher(Clock, ifc.CLOCK, q)
                          if self.mode == 'lockstep' else None)
        self.sub_voltage = self.io.create_subscription(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE,
                                                       lambda _: None, q)
        self.loop = TakeLoop(self.io, [self.sub_voltage])
        self.pub_diag = self.create_publisher(ifc.DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        self.create_service(Trigger, '~/start', self._on_start)
        # Wall-clock (steady) timer: diagnostics must flow even while sim time stands still.
        self.create_timer(1.0, self.publish_diagnostics,
                          clock=NodeClock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'EWB plant: {self.mode}, {self.values["rate_hz"]:g} Hz, mu_p={self.values["pad_mu"]}, '
            f'eta_p={self.values["screw_efficiency"]}')

    # -- parameters ---------------------------------------------------------------------------
    def _validate(self, v: dict) -> None:
        params = (self.params if hasattr(self, 'params')
                  else load_params(v['params_file'] or None))
        try:
            profile = parse_mu_profile(v['pad_mu'])
        except (ValueError, OSError) as exc:
            raise ValueError(f'pad_mu={v["pad_mu"]!r}: {exc}') from None
        horizon = max(float(v['duration_s']), 10.0)
        for t in np.linspace(0.0, horizon, 401):
            try:
                check_pad_mu(params, profile(float(t)), 'pad_mu')
            except ParameterError as exc:
                raise ValueError(f'pad_mu={v["pad_mu"]!r} at t={t:.3g} s: {exc.reason}') from None
        eta = v['screw_efficiency']
        if not (isinstance(eta, float) and math.isfinite(eta) and 0.0 < eta <= 1.0):
            raise ValueError(f'screw_efficiency={eta!r}: must lie in (0, 1]')

    def _apply(self, values: dict, changed: dict) -> None:
        # Attribute assignment is atomic: the loop thread sees the old or the new profile.
        if 'pad_mu' in changed:
            self.sim.pad_mu_profile = parse_mu_profile(changed['pad_mu'])
        if 'screw_efficiency' in changed:
            self.sim.screw_efficiency = float(changed['screw_efficiency'])
        self.values.update(changed)
        self.get_logger().info(f'parameters changed: {changed}')

    # -- start / diagnostics ------------------------------------------------------------------
    def _on_start(self, request, response):
        self.started.set()
        response.success = True
        response.message = 'started'
        return response

    def _peers_ready(self) -> bool:
        return (self.pub_encoder.get_subscription_count() > 0
                and self.sub_voltage.get_publisher_count() > 0)

    def publish_diagnostics(self, level: int | None = None, message: str = '') -> None:
        if level is None:
            if self.finished:
                level, message = OK, 'finished'
            elif not self.started.is_set():
                level, message = OK, 'waiting for start'
            elif self.last_problem:
                level, message = WARN, self.last_problem
            else:
                level, message = OK, 'running'
        with self._lock:
            values = dict(self.counts)
        values.update(mode=self.mode, sim_time_s=self.step_index * self.dt,
                      clamp_force_N=self.sim.clamp_force_N,
                      pad_mu=self.sim.pad_mu_profile(self.step_index * self.dt))
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), 'ewb_plant',
                                               'ewb_corner_module', level, message, values))

    def refuse(self, reason: str) -> None:
        with self._lock:
            self.counts['refused_voltage'] += 1
        self.last_problem = reason
        self.get_logger().warn(reason, throttle_duration_sec=1.0)
        self.publish_diagnostics(WARN, reason)

    # -- the loop -----------------------------------------------------------------------------
    def publish_sample(self, t_ns: int, pad_mu: float, voltage: float, energy: float) -> None:
        x = self.sim.state
        force = self.sim.clamp_force_N
        if not np.all(np.isfinite(x)):
            raise FloatingPointError('plant state became non-finite')
        mu_now = pad_mu if math.isfinite(pad_mu) else self.sim.pad_mu_profile(self.sim.t_s)
        # The encoder first: it is what the controller waits for.
        self.pub_encoder.publish(ifc.encoder_msg(t_ns, float(x[2]), float(x[3])))
        self.pub_force.publish(ifc.wrench_msg(t_ns, force, mu_now * force))
        self.pub_mu.publish(ifc.scalar_msg(t_ns, mu_now))
        self.pub_motor.publish(ifc.scalar_msg(t_ns, float(x[4]), voltage, energy))
        with self._lock:
            self.counts['published'] += 1       # samples on each of the four plant topics
        if self.pub_clock is not None and (t_ns == 0 or t_ns >= self.next_clock_ns):
            self.pub_clock.publish(Clock(clock=ifc.ns_to_stamp(t_ns)))
            self.next_clock_ns = t_ns + int(round(self.values['clock_period_s'] * 1e9))

    def valid_voltage(self, msg) -> float | None:
        u = msg.vector.x
        if not math.isfinite(u):
            self.refuse(f'refused motor_voltage={u!r} (stamp {ifc.stamp_to_s(msg.header.stamp):.6f}'
                        ' s): not finite; the previous command stays in force')
            return None
        return float(u)

    def wait_for_start(self) -> bool:
        while running():
            if self.started.wait(0.05):
                return True
            if self.values['autostart'] and self._peers_ready():
                time.sleep(0.5)     # let the rest of discovery settle before the first sample
                self.started.set()
        return False

    def run(self) -> None:
        if not self.wait_for_start():
            return
        # Matching is one-sided in DDS: the subscribers may see us before we see them, and a
        # sample published in between is lost. Wait (bounded) for every output to be matched.
        outputs = [self.pub_encoder, self.pub_force, self.pub_mu, self.pub_motor]
        deadline = time.monotonic() + 2.0
        while (any(p.get_subscription_count() == 0 for p in outputs)
               and time.monotonic() < deadline and running()):
            time.sleep(0.01)
        self.get_logger().info('simulation started')
        self.t_run_start = time.monotonic()
        if self.mode == 'lockstep':
            self.run_lockstep()
        else:
            self.run_realtime()

    def done(self) -> bool:
        return self.steps_total > 0 and self.step_index >= self.steps_total

    def finish(self) -> None:
        self.finished = True
        with self._lock:
            self.counts['run_wall_s'] = round(time.monotonic() - self.t_run_start, 6)
            if self.round_trips_s:
                rtt = np.sort(np.array(self.round_trips_s)) * 1e6
                self.counts.update(rtt_p50_us=round(float(np.percentile(rtt, 50)), 1),
                                   rtt_p99_us=round(float(np.percentile(rtt, 99)), 1),
                                   rtt_max_us=round(float(rtt[-1]), 1))
        self.get_logger().info(f'finished after {self.step_index} steps')
        # The process stays up (services, diagnostics) until stopped: tools can read the end.
        self.publish_diagnostics()

    def run_lockstep(self) -> None:
        t_ns = 0
        self.publish_sample(t_ns, math.nan, 0.0, 0.0)
        while running():
            for _, msg in self.loop.take(0.1):
                u = self.valid_voltage(msg)
                if u is None:
                    continue
                if ifc.stamp_to_ns(msg.header.stamp) != t_ns or self.finished:
                    with self._lock:
                        self.counts['stale_voltage'] += 1
                    continue
                sample = self.sim.step(u, self.dt)
                self.step_index += 1
                # k * dt exactly (not accumulated), as the offline runner does.
                self.sim.t_s = self.step_index * self.dt
                t_ns = self.step_index * self.dt_ns
                with self._lock:
                    self.counts['steps'] += 1
                self.publish_sample(t_ns, sample.pad_mu, sample.voltage_applied_V,
                                    sample.step_energy_J)
                if self.done():
                    self.finish()

    def run_realtime(self) -> None:
        request_realtime_priority(self, self.values['realtime_priority'])
        clock = self.get_clock()
        u = 0.0
        answered = True
        t_start = time.monotonic()
        last_stamp = clock.now().nanoseconds
        self.publish_sample(last_stamp, math.nan, 0.0, 0.0)
        published_at = time.monotonic()
        while running() and not self.finished:
            deadline = t_start + (self.step_index + 1) * self.dt
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                for _, msg in self.loop.take(remaining):
                    v = self.valid_voltage(msg)
                    if v is None:
                        continue
                    u = v
                    if ifc.stamp_to_ns(msg.header.stamp) == last_stamp and not answered:
                        answered = True
                        self.round_trips_s.append(time.monotonic() - published_at)
                if not running():
                    return
            # The schedule slipped by whole periods: the plant still lives them (held voltage).
            behind = int((time.monotonic() - deadline) / self.dt)
            with self._lock:
                self.counts['late'] += 0 if answered else 1
                self.counts['overrun_steps'] += behind
                self.counts['steps'] += 1 + behind
            for _ in range(behind + 1):
                sample = self.sim.step(u, self.dt)
                self.step_index += 1
                self.sim.t_s = self.step_index * self.dt
            last_stamp = clock.now().nanoseconds
            answered = False
            self.publish_sample(last_stamp, sample.pad_mu, sample.voltage_applied_V,
                                sample.step_energy_J)
            published_at = time.monotonic()
            if self.done():
                self.finish()


def main(args=None) -> None:
    run_node_process(PlantNode, args)


if __name__ == '__main__':
    main()
