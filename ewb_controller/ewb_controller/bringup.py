"""``ewb-bringup``: run a scenario through the ROS nodes, as separate processes.

Starts the plant, controller and demand player, collects every topic in this process, starts
the plant once everything is connected, waits for the scenario's end, stops the nodes (SIGINT,
then SIGTERM, then SIGKILL; no orphans) and writes the same ``metrics.json`` and ``trace.csv`` as
``ewb-sim run``, computed from what came over the topics. If a node dies during the run it says
which, stops the others and exits 1.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from ewb_controller.sim.spec import (SpecError, add_run_arguments, out_dir_ok, spec_from_args,
                                     RunSpec)

__all__ = ['main', 'Collector', 'NodeProcesses']

STOP_TIMEOUT_S = 5.0
STALL_S = 3.0
#: The collector wakes at most this often during a run (messages wait in the QoS history).
COLLECT_BATCH_S = 0.01
#: SCHED_FIFO priority asked for the plant's and controller's loops in realtime mode.
REALTIME_PRIORITY = 50


class NodeProcesses:
    """The three node processes of a scenario, reaped on every path out."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], log_dir: Path | None) -> None:
        from ewb_msgs_py.runtime import PARENT_PID_ENV
        out = open(log_dir / f'{name}.log', 'w') if log_dir else subprocess.DEVNULL
        # Own process group: a Ctrl-C at the terminal reaches us, and we stop them in order.
        # ...and the node stops itself if we die without stopping it (runtime.stop_with_parent).
        env = dict(os.environ, **{PARENT_PID_ENV: str(os.getpid())})
        self.procs[name] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out,
                                            stderr=subprocess.STDOUT, start_new_session=True,
                                            env=env)

    def crashed(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def stop(self) -> dict[str, int]:
        # The recorder last, so the bag holds the nodes' final status (their publish counters).
        self._stop([p for n, p in self.procs.items() if n != 'recorder'])
        self._stop([p for n, p in self.procs.items() if n == 'recorder'])
        for p in self.procs.values():
            # Whatever the node left in its group (the ROS wheels re-exec the interpreter).
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        return {n: p.returncode for n, p in self.procs.items()}

    @staticmethod
    def _stop(procs: list[subprocess.Popen]) -> None:
        for sig, wait in ((signal.SIGINT, STOP_TIMEOUT_S), (signal.SIGTERM, STOP_TIMEOUT_S),
                          (signal.SIGKILL, STOP_TIMEOUT_S)):
            alive = [p for p in procs if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for p in alive:
                try:
                    p.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass


def node_commands(spec: RunSpec, mode: str, bin_dir: Path) -> dict[str, list[str]]:
    common = ['--ros-args', '--log-level', 'warn']
    sim_time = ['-p', f'use_sim_time:={"true" if mode == "lockstep" else "false"}']
    params_file = ['-p', f'params_file:={spec.params_path}'] if spec.params_path else []
    plant = [str(bin_dir / 'ewb-plant'), *common, *params_file,
             '-p', f'pad_mu:={spec.mu_profile}', '-p', f'screw_efficiency:={float(spec.eta)!r}',
             '-p', f'rate_hz:={float(spec.rate_hz)!r}', '-p', f'mode:={mode}',
             '-p', f'duration_s:={float(spec.duration_s)!r}', '-p', 'autostart:=false']
    rt = ['-p', f'realtime_priority:={REALTIME_PRIORITY}'] if mode == 'realtime' else []
    plant += rt
    controller = [str(bin_dir / 'ewb-controller'), *common, *params_file, *sim_time, *rt,
                  '-p', f'controller:={spec.controller}', '-p', f'estimator:={spec.estimator}',
                  '-p', f'reference:={spec.reference}', '-p', f'mode:={mode}']
    demand = [str(bin_dir / 'ewb-demand'), *common, *sim_time,
              '-p', f'profile:=step:{float(spec.force_N)!r}', '-p', f'mode:={mode}',
              # Lockstep: the control-rate grid; realtime: a step needs no 1 kHz stream.
              '-p', f'rate_hz:={float(spec.rate_hz) if mode == "lockstep" else 50.0!r}']
    return {'plant': plant, 'controller': controller, 'demand': demand}


class Collector:
    """Subscribes to every EWB topic and assembles the run's trace from the stamps."""

    def __init__(self) -> None:
        import rclpy
        from ewb_msgs_py import interface as ifc
        from ewb_msgs_py.runtime import TakeLoop
        self.ifc = ifc
        self.node = rclpy.create_node('ewb_bringup')
        # Every EWB topic but /clock, diagnostics last: the plant's own counters (late periods)
        # end up in timing.json.
        self.names = [t for t in ifc.EWB_TOPICS if t not in (ifc.CLOCK, ifc.DIAGNOSTICS)]
        self.names.append(ifc.DIAGNOSTICS)
        self.subs = [self.node.create_subscription(ifc.message_class(name), name,
                                                   lambda _: None, ifc.qos_for(name))
                     for name in self.names]
        # Raw CDR bytes: deserialising 8 topics at 1 kHz in Python would load the machine the
        # loop runs on; it is done once, after the run.
        self.loop = TakeLoop(self.node, self.subs, raw=True)
        self.types = {name: sub.msg_type for name, sub in zip(self.names, self.subs)}
        self.raw: dict[str, list[bytes]] = {name: [] for name in self.names}
        self._decoded: dict[str, list] = {}
        self._diagnostics_seen, self._finished = 0, False
        from std_srvs.srv import Trigger
        # Its own node: spinning the collector's node for the service answer would let the
        # executor take (and drop) samples arriving meanwhile - the run's first sample among them.
        self.client_node = rclpy.create_node('ewb_bringup_client')
        self.start_client = self.client_node.create_client(Trigger, ifc.PLANT_START_SERVICE)

    def connected(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self.subs)

    def last_status(self, name: str) -> dict[str, str]:
        for arr in reversed(self.data[self.ifc.DIAGNOSTICS]):
            for st in arr.status:
                if st.name == name:
                    return {kv.key: kv.value for kv in st.values}
        return {}

    def poll(self, timeout_s: float) -> None:
        for index, data in self.loop.take(timeout_s):
            self.raw[self.names[index]].append(data)

    def count(self, name: str) -> int:
        return len(self.raw[name])

    @property
    def data(self) -> dict[str, list]:
        from rclpy.serialization import deserialize_message
        for name, blobs in self.raw.items():
            done = self._decoded.setdefault(name, [])
            done.extend(deserialize_message(b, self.types[name]) for b in blobs[len(done):])
        return self._decoded

    def plant_finished(self) -> bool:
        """Whether the plant said 'finished' on /diagnostics (looks at new messages only)."""
        from rclpy.serialization import deserialize_message
        blobs = self.raw[self.ifc.DIAGNOSTICS]
        while self._diagnostics_seen < len(blobs) and not self._finished:
            arr = deserialize_message(blobs[self._diagnostics_seen],
                                      self.types[self.ifc.DIAGNOSTICS])
            self._diagnostics_seen += 1
            self._finished = any(st.name == 'ewb_plant' and st.message == 'finished'
                                 for st in arr.status)
        return self._finished

    def start_plant(self, timeout_s: float = 30.0) -> None:
        import rclpy
        from std_srvs.srv import Trigger
        if not self.start_client.wait_for_service(timeout_sec=timeout_s):
            raise RuntimeError(f'{self.ifc.PLANT_START_SERVICE} did not appear')
        future = self.start_client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self.client_node, future, timeout_sec=timeout_s)
        if not future.done() or not future.result().success:
            raise RuntimeError('the plant did not start')

    def trace(self, steps: int):
        return trace_from_topics(self.data, steps)

    def close(self) -> None:
        self.client_node.destroy_node()
        self.node.destroy_node()


def trace_from_topics(data: dict[str, list], steps: int | None = None):
    """The run's trace from per-topic message lists, in the offline runner's row layout.

    Row k pairs the encoder sample at t_k with the command answering it and with the plant's
    report of the step that followed (applied voltage, its energy, the mu it used), exactly as
    :func:`ewb_controller.sim.runner.simulate` records it. Works on rclpy messages and on
    mcap-ros2 decoded ones alike (same field names). Returns (trace, voltages by stamp, stamps).
    """
    from ewb_controller.sim.metrics import Trace
    from ewb_msgs_py.interface import (CLAMP_FORCE, CLAMP_FORCE_DEMAND, ENCODER, MOTOR_VOLTAGE,
                                       PAD_MU, PAD_MU_ESTIMATE, PLANT_MOTOR)

    def ns(stamp) -> int:
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)

    def by_stamp(name, get):
        return {ns(m.header.stamp): get(m) for m in data.get(name, [])}
    enc = sorted((ns(m.header.stamp), m.position[0], m.velocity[0])
                 for m in data.get(ENCODER, []))
    force = by_stamp(CLAMP_FORCE, lambda m: m.wrench.force.z)
    mu = by_stamp(PAD_MU, lambda m: m.vector.x)
    motor = by_stamp(PLANT_MOTOR, lambda m: (m.vector.x, m.vector.y, m.vector.z))
    volt = by_stamp(MOTOR_VOLTAGE, lambda m: m.vector.x)
    mu_hat = by_stamp(PAD_MU_ESTIMATE, lambda m: m.vector.x)
    demands = sorted((ns(m.header.stamp), m.wrench.force.z)
                     for m in data.get(CLAMP_FORCE_DEMAND, []))
    stamps = [e[0] for e in enc]
    if steps is None:
        steps = max(0, len(enc) - 1)
    t0 = stamps[0] if stamps else 0
    rows, energy = [], []
    di, current_demand = 0, math.nan
    nan3 = (math.nan, math.nan, math.nan)
    for k in range(min(steps, len(enc) - 1)):
        t_ns, theta, omega = enc[k]
        nxt = stamps[k + 1]
        while di < len(demands) and demands[di][0] <= t_ns:
            current_demand = demands[di][1]
            di += 1
        current, _, _ = motor.get(t_ns, nan3)
        _, applied, step_energy = motor.get(nxt, nan3)
        rows.append(((t_ns - t0) * 1e-9, current_demand, force.get(t_ns, math.nan),
                     applied if math.isfinite(applied) else volt.get(t_ns, math.nan),
                     theta, omega, current, mu.get(nxt, math.nan), mu_hat.get(t_ns, math.nan)))
        energy.append(step_energy)
    return Trace.from_rows(rows, energy, diverged=False), volt, stamps


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='ewb-bringup', description='Run a scenario through '
                                     'the ROS 2 nodes (separate processes) and write its '
                                     'metrics.json and trace.csv from the topics.')
    add_run_arguments(parser)
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='lockstep: deterministic, /clock from the plant; realtime: '
                        'wall-clock schedule [%(default)s]')
    parser.add_argument('--out', required=True, metavar='DIR', help='output directory')
    parser.add_argument('--record', default=None, metavar='DIR',
                        help='also record every EWB topic into this bag directory '
                        '(rosbag2 layout, MCAP; must not exist)')
    parser.add_argument('--timeout', type=float, default=600.0, metavar='S',
                        help='give up (exit 1) after this much wall time [%(default)s]')
    return parser


def run_bringup(spec: RunSpec, mode: str, out: Path, timeout_s: float,
                record: str | None = None) -> int:
    import rclpy
    from ewb_controller.sim.io import write_metrics_json, write_trace_csv
    from ewb_controller.sim.metrics import compute_metrics
    bin_dir = Path(sys.executable).parent
    out.mkdir(parents=True, exist_ok=True)
    steps = spec.scenario().steps
    procs = NodeProcesses()
    rclpy.init()
    collector = None
    status = 0
    try:
        collector = Collector()
        commands = node_commands(spec, mode, bin_dir)
        if record is not None:
            commands['recorder'] = [str(bin_dir / 'ewb-recorder'), '--ros-args', '--log-level',
                                    'warn', '-p', f'output:={record}']
            if mode == 'realtime':
                # Below the loop threads: the loop first, then the bag.
                commands['recorder'] += ['-p', f'realtime_priority:={REALTIME_PRIORITY - 10}']
        for name, argv in commands.items():
            procs.start(name, argv, out)
        deadline = time.monotonic() + timeout_s
        from ewb_msgs_py import interface as ifc
        # The recorder's subscription on the encoder makes three subscribers with ours and the
        # controller's: the run starts only once it listens.
        wanted = 3 if record is not None else 2
        while (not collector.connected()
               or collector.node.count_subscribers(ifc.ENCODER) < wanted):
            collector.poll(0.05)
            crashed = procs.crashed()
            if crashed:
                raise RuntimeError('; '.join(
                    f'node {n} exited with code {c} before the run (log: {out / (n + ".log")})'
                    for n, c in crashed))
            if time.monotonic() > deadline:
                raise RuntimeError('nodes did not connect')
        # Our readers see the writers before the writers see us; give the other side time.
        settle = time.monotonic() + 1.0
        while time.monotonic() < settle:
            collector.poll(0.05)
        collector.start_plant()
        # The plant publishes the sample at t=0 and then one more per step.
        from ewb_msgs_py import interface as ifc
        last_count, last_change = 0, time.monotonic()
        # A realtime plant that fell behind lived several periods per sample: it says when done.
        while collector.count(ifc.ENCODER) < steps + 1 and not collector.plant_finished():
            collector.poll(0.05)
            # Take in batches: a wake-up per message on 8 topics at 1 kHz cost this process
            # ~2/3 of a core, taken from the loop it watches. The history depth holds a batch.
            time.sleep(COLLECT_BATCH_S)
            count = collector.count(ifc.ENCODER)
            if count != last_count:
                last_count, last_change = count, time.monotonic()
            elif time.monotonic() - last_change > STALL_S:
                print(f'ewb-bringup: no encoder sample for {STALL_S:g} s after {count} of '
                      f'{steps + 1}; stopping', file=sys.stderr)
                status = 1
                break
            crashed = procs.crashed()
            if crashed:
                for name, code in crashed:
                    print(f'ewb-bringup: node {name} exited with code {code} during the run '
                          f'(log: {out / (name + ".log")})', file=sys.stderr)
                status = 1
                break
            if time.monotonic() > deadline:
                print(f'ewb-bringup: timed out after {timeout_s:g} s', file=sys.stderr)
                status = 1
                break
        # Let the answers to the last sample arrive.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            collector.poll(0.05)
        trace, volt, stamps = collector.trace(steps)
        if len(trace.t):
            metrics = compute_metrics(trace)
            write_metrics_json(out / 'metrics.json', metrics)
            write_trace_csv(out / 'trace.csv', trace)
            end = time.monotonic() + 1.5   # the plant's next 1 Hz diagnostics
            while (time.monotonic() < end
                   and 'run_wall_s' not in collector.last_status('ewb_plant')):
                collector.poll(0.05)
            late = _late_share(volt, stamps, steps)
            plant = collector.last_status('ewb_plant')
            late.update({k: int(plant[k]) for k in ('late', 'steps', 'published', 'overrun_steps',
                                                   'refused_voltage', 'stale_voltage')
                         if k in plant})
            late.update({k: float(plant[k]) for k in ('run_wall_s', 'rtt_p50_us',
                                                     'rtt_p99_us', 'rtt_max_us') if k in plant})
            if late.get('steps'):
                late['late_share'] = late.get('late', 0) / late['steps']
            (out / 'timing.json').write_text(json.dumps(late, indent=2) + '\n')
            print(f'ewb-bringup: {mode}, controller={spec.controller}, mu={spec.mu_profile}, '
                  f'{len(trace.t)} periods')
            for key, value in metrics.items():
                print(f'  {key:<22} {value:.6g}' if isinstance(value, float)
                      else f'  {key:<22} {value}')
            print(f'  {"missing_periods":<22} {late["missing_commands"]}')
            if mode == 'realtime' and 'late_share' in late:
                print(f'  {"late_share":<22} {late["late_share"]:.4f}')
            print(f'metrics: {out / "metrics.json"}')
        else:
            status = 1
    except RuntimeError as exc:
        print(f'ewb-bringup: {exc}', file=sys.stderr)
        status = 1
    finally:
        codes = procs.stop()
        if collector is not None:
            collector.close()
        rclpy.try_shutdown()
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
    if bad and status == 0:
        print(f'ewb-bringup: nodes exited abnormally: {bad}', file=sys.stderr)
        status = 1
    return status


def _late_share(volt: dict, stamps: list[int], steps: int) -> dict:
    answered = sum(1 for s in stamps[:steps] if s in volt)
    periods = min(steps, len(stamps))
    return {'periods': periods, 'missing_commands': periods - answered}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        out = out_dir_ok(args.out)
        spec = spec_from_args(args)
        if spec.controller == 'full-smc':
            raise SpecError('--controller=full-smc: needs the full state at ~50 kHz; '
                            'offline only (ewb-sim run)')
    except SpecError as exc:
        parser.error(str(exc))
    if args.record is not None and Path(args.record).exists():
        parser.error(f'--record={args.record!r}: exists already (a bag is never overwritten)')
    return run_bringup(spec, args.mode, out, args.timeout, args.record)


if __name__ == '__main__':
    sys.exit(main())
