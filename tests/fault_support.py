"""Support for the fault campaign: a live loop of node processes, faults injected into it, and
the figures every fault is judged by (max clamp force, time to ERROR, what the plant applied).
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from ewb_msgs_py import interface as ifc
from ros_support import (NodeProcess, Probe, all_finite, processes_in_groups, stat_fields,
                         status_values)

ERROR = b'\x02'
TOPICS = (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PLANT_MOTOR, ifc.MOTOR_VOLTAGE,
          ifc.CLAMP_FORCE_DEMAND, ifc.PAD_MU_ESTIMATE, ifc.CLAMP_FORCE_ESTIMATE, ifc.PAD_MU,
          ifc.DIAGNOSTICS)
PLANT, CONTROLLER, DEMAND = '/ewb_plant', '/ewb_controller', '/ewb_demand'
#: SCHED_FIFO for the loop as ewb-bringup asks it (CI runs as root; elsewhere nodes warn).
PRIORITY = 50
#: A fail-safe window opens this long before the plant's entry stamp: the command that came
#: too late was due a timeout earlier, and the force may start to fall with the sample before.
FAILSAFE_LEAD_S = 0.02
#: The probe's threads (its take loop and this process' DDS threads) run SCHED_FIFO too, below
#: every thread of the nodes: an observer at normal priority on two cores shared with three
#: SCHED_FIFO nodes fell 50-200 ms behind and lost samples (its socket buffers overflowed while
#: its receive thread waited), so the figures judged the observer, not the nodes.
OBSERVER_PRIORITY = 40


def _observer_priority(on: bool, tids: list[int] | None = None) -> list[int]:
    """SCHED_FIFO at OBSERVER_PRIORITY for this process' threads but the main one (the test
    itself stays ordinary), or back to normal; returns the threads changed."""
    from ewb_runtime.realtime import thread_ids
    import threading
    main = threading.main_thread().native_id
    changed = []
    for tid in (tids if tids is not None else thread_ids()):
        if tid == main:
            continue
        try:
            if on:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(OBSERVER_PRIORITY))
            else:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            changed.append(tid)
        except (PermissionError, ProcessLookupError, OSError):
            pass
    return changed


@dataclasses.dataclass
class Figures:
    """What a fault did, as measured from outside."""

    fault: str
    max_clamp_force_N: float
    error_after_s: float | None        #: from the fault to the first ERROR the probe saw
    error_stamped_after_s: float | None  #: from the fault to that ERROR's stamp (realtime)
    error_node: str
    error_message: str
    stale_command_held_s: float | None  #: plant: last command's sample to the fail-safe
    finite: bool

    def line(self) -> str:
        err = ('no ERROR' if self.error_after_s is None
               else f'ERROR from {self.error_node} after {1e3 * self.error_after_s:.1f} ms'
                    + ('' if self.error_stamped_after_s is None else
                       f' (stamped {1e3 * self.error_stamped_after_s:.1f} ms)'))
        held = ('' if self.stale_command_held_s is None
                else f', stale command held {1e3 * self.stale_command_held_s:.1f} ms')
        return (f'{self.fault}: max clamp force {self.max_clamp_force_N / 1e3:.1f} kN, {err}'
                f'{held}, all published values finite: {self.finite}')


def outside_of(t: np.ndarray, windows: list[tuple[float, float]]) -> np.ndarray:
    """Where the sample times ``t`` fall in none of ``windows``."""
    out = np.ones(len(t), dtype=bool)
    for a, b in windows:
        out &= ~((t >= a) & (t <= b))
    return out


class Loop:
    """Plant, controller and demand player as processes, and a probe on every topic."""

    def __init__(self, tmp_path: Path, mode: str = 'realtime', demand: str = 'step:20000',
                 pad_mu: str = '0.35', plant: dict[str, Any] | None = None,
                 controller: dict[str, Any] | None = None,
                 demand_params: dict[str, Any] | None = None,
                 env: dict[str, dict[str, str]] | None = None,
                 prefix: dict[str, list[str]] | None = None) -> None:
        """``env``/``prefix`` per node name: extra environment, and a command run before the
        node's (e.g. ``ip netns exec NS``)."""
        self.mode = mode
        self.tmp_path = tmp_path
        self.probe = Probe(TOPICS)
        self._observer_tids = _observer_priority(True) if mode == 'realtime' else []
        # The loops as ewb-bringup runs them: in realtime SCHED_FIFO, idle CPUs polling.
        rt = {'realtime_priority': PRIORITY} if mode == 'realtime' else {}
        loop = {**rt, 'cpu_latency_us': 0} if mode == 'realtime' else {}
        env, prefix = env or {}, prefix or {}
        params = {
            'plant': ('ewb-plant', {'pad_mu': pad_mu, 'mode': mode, **loop, **(plant or {})}),
            'controller': ('ewb-controller', {'mode': mode, **loop, **(controller or {})}),
            'demand': ('ewb-demand', {'profile': demand, 'mode': mode,
                                      'rate_hz': 50.0 if mode == 'realtime' else 1000.0,
                                      **({'realtime_priority': PRIORITY - 5} if rt else {}),
                                      **(demand_params or {})}),
        }
        self.nodes = {name: NodeProcess(name, exe, p, tmp_path, extra_env=env.get(name),
                                        prefix=prefix.get(name))
                      for name, (exe, p) in params.items()}
        self.extra: list[NodeProcess] = []

    # -- running --------------------------------------------------------------------------------
    def wait_sim_time(self, seconds: float, timeout: float = 60.0,
                      topic: str = ifc.ENCODER) -> None:
        """Until ``seconds`` of samples have been published on ``topic`` (from the first the
        probe saw): the plant's encoder by default, the controller's commands with
        ``topic=ifc.MOTOR_VOLTAGE`` (the ramp starts at its first sample, the plant's clock may
        have run for a while before)."""
        from ewb_msgs_py import cdr
        raw = self.probe.raw[topic]
        stamp = (lambda d: cdr.decode_encoder(d)[0]) if topic == ifc.ENCODER else \
            (lambda d: cdr.decode_vector3(d)[0])

        def span() -> float:
            if len(raw) < 2:
                return -1.0
            return (stamp(raw[-1][1]) - stamp(raw[0][1])) * 1e-9
        # The probe must see the plant too, or the figures are judged on nothing.
        ready = (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PLANT_MOTOR)
        self.probe.wait_for(lambda: all(self.probe.raw[r] for r in ready), timeout,
                            'the plant on the probe')
        self.probe.wait_for(lambda: span() >= seconds, timeout, f'{seconds} s of {topic}')

    def wait_matched(self, timeout: float = 30.0) -> None:
        """Until the probe has matched every node's writers (its view starts complete)."""
        writers = {ifc.ENCODER: 1, ifc.CLAMP_FORCE: 1, ifc.PLANT_MOTOR: 1, ifc.MOTOR_VOLTAGE: 1,
                   ifc.CLAMP_FORCE_DEMAND: 1, ifc.PAD_MU_ESTIMATE: 1, ifc.DIAGNOSTICS: 3}
        subs = dict(zip(self.probe.topics, self.probe.loop.subscriptions))

        def matched() -> bool:
            return all(subs[t].get_publisher_count()
                       >= n + (t in self.probe._publishers) for t, n in writers.items())
        self.probe.wait_for(matched, timeout, 'the probe matching every node')

    def wait_force(self, low_N: float, high_N: float = math.inf, hold_s: float = 0.0,
                   timeout: float = 60.0) -> float:
        """Until the plant's clamp force has stayed within [low_N, high_N] for ``hold_s`` of
        sample time (the newest samples the probe has); returns the newest force. A fault is
        injected at a state of the brake, not at a time: a node's start can shift the ramp."""
        from ewb_msgs_py import cdr
        raw = self.probe.raw[ifc.CLAMP_FORCE]
        self.wait_matched(timeout)

        def held() -> bool:
            n = len(raw)
            if n == 0:
                return False
            t_end = cdr.decode_wrench(raw[n - 1][1])[0]
            # Realtime: the newest sample must be news. A reader that matches late receives the
            # plant's history (transient local) in a burst, seconds old.
            if self.mode == 'realtime' and time.time_ns() - t_end > 20_000_000:
                return False
            for i in range(n - 1, -1, -1):
                t_ns, _, force, _ = cdr.decode_wrench(raw[i][1])
                if not low_N <= force <= high_N:
                    return False
                if (t_end - t_ns) * 1e-9 >= hold_s:
                    return True
            return False
        self.probe.wait_for(held, timeout, f'clamp force in [{low_N}, {high_N}] N for {hold_s} s')
        return cdr.decode_wrench(raw[-1][1])[2]

    def stamps(self, topic: str) -> list[float]:
        return [ifc.stamp_to_s(m.header.stamp) for _, m in self.probe.messages(topic)
                if getattr(m, 'position', [0.0])]

    def start_extra(self, name: str, executable: str, params: dict[str, Any],
                    ros_args: list[str] | None = None) -> NodeProcess:
        n = NodeProcess(name, executable, params, self.tmp_path, ros_args=ros_args)
        self.extra.append(n)
        return n

    def signal(self, name: str, sig: int) -> float:
        """Send ``sig`` to a node's process group; returns the monotonic time of the fault."""
        proc = self.nodes[name].proc
        t = time.monotonic()
        os.killpg(proc.pid, sig)
        return t

    def processes(self, *names: str) -> list[int]:
        """The processes of these nodes (their process groups)."""
        return processes_in_groups({self.nodes[n].proc.pid for n in names})

    @staticmethod
    def main_threads_asleep(pids: list[int]) -> bool:
        """Whether the main thread of every one of these processes is asleep (state S), as a
        loop is in its wait between periods (one read of /proc per process: a 1 ms loop's
        wait is short)."""
        try:
            return all(stat_fields(pid)[0] == 'S' for pid in pids)
        except OSError:
            return False

    def stop(self) -> dict[str, int]:
        codes = {}
        for n in self.extra:
            codes[n.name] = n.stop()
        for name in ('plant', 'controller', 'demand'):
            node = self.nodes[name]
            if node.proc.poll() is None:
                try:
                    os.killpg(node.proc.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            codes[name] = node.stop()
        self.probe.close()
        _observer_priority(False, self._observer_tids)
        return codes

    def logs_clean(self) -> list[str]:
        bad = []
        for n in [*self.nodes.values(), *self.extra]:
            log = n.log()
            if 'Traceback' in log or 'Segmentation' in log:
                bad.append(f'{n.name}: {log[-1500:]}')
        return bad

    # -- figures --------------------------------------------------------------------------------
    def force(self) -> tuple[np.ndarray, np.ndarray]:
        msgs = self.probe.messages(ifc.CLAMP_FORCE)
        t = np.array([ifc.stamp_to_s(m.header.stamp) for _, m in msgs])
        return t, np.array([m.wrench.force.z for _, m in msgs])

    def applied(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamp and applied voltage of each plant step (the motor topic of the sample after)."""
        msgs = self.probe.messages(ifc.PLANT_MOTOR)
        t = np.array([ifc.stamp_to_s(m.header.stamp) for _, m in msgs])
        return t, np.array([m.vector.y for _, m in msgs])

    def first_error(self, after: float, node: str | None = None,
                    contains: str = '') -> tuple[float, str, str, float] | None:
        """The first ERROR status after ``after`` (of ``node``, naming ``contains``): when the
        probe received it, the node, the message, and the array's stamp."""
        for t, arr in self.probe.messages(ifc.DIAGNOSTICS):
            if t < after:
                continue
            for st in arr.status:
                if st.level == ERROR and (node is None or st.name == node) \
                        and contains in st.message:
                    return t, st.name, st.message, ifc.stamp_to_s(arr.header.stamp)
        return None

    def counter(self, node: str, key: str, before: float | None = None) -> int:
        """A node's counter in its last status (received before ``before``), 0 if none."""
        sts = [st for t, st in self.probe.statuses(node) if before is None or t < before]
        return int(status_values(sts[-1]).get(key, 0)) if sts else 0

    def last_status(self, node: str) -> dict[str, str]:
        sts = self.probe.statuses(node)
        return status_values(sts[-1][1]) if sts else {}

    def figures(self, fault: str, t_fault: float, error_node: str | None = None,
                error_contains: str = '', held: bool = False) -> Figures:
        _, force = self.force()
        err = self.first_error(t_fault, error_node, error_contains)
        held_s = self.stale_command_held(t_fault) if held else None
        ok, _ = all_finite(self.probe, TOPICS[:-1])
        # Realtime stamps are system time; the probe's clock is monotonic.
        wall_to_mono = time.monotonic() - time.time()
        return Figures(fault, float(np.max(force)) if len(force) else math.nan,
                       None if err is None else err[0] - t_fault,
                       None if err is None else err[3] + wall_to_mono - t_fault,
                       err[1] if err else '', err[2] if err else '', held_s, ok)

    def errors_since(self, node: str, wall_s: float) -> list[str]:
        """The node's ERROR statuses stamped after ``wall_s``: stamp relative to it, message."""
        return [f'{ifc.stamp_to_s(arr.header.stamp) - wall_s:+.3f} s {st.message[:120]}'
                for _, arr in self.probe.messages(ifc.DIAGNOSTICS) for st in arr.status
                if st.name == node and st.level == ERROR
                and ifc.stamp_to_s(arr.header.stamp) > wall_s][:10]

    def timeline(self, node: str, wall_s: float, n: int = 12) -> list[str]:
        """The node's non-OK statuses stamped after ``wall_s``: stamp relative to it, level,
        message (for a failure's report)."""
        return [f'{ifc.stamp_to_s(arr.header.stamp) - wall_s:+.3f} s L{st.level[0]} '
                f'{st.message[:100]}'
                for _, arr in self.probe.messages(ifc.DIAGNOSTICS) for st in arr.status
                if st.name == node and st.level != b'\x00'
                and ifc.stamp_to_s(arr.header.stamp) > wall_s][:n]

    def failsafe_windows(self, settle_s: float = 0.5) -> list[tuple[float, float]]:
        """Sample-time windows (system time, s) from each fail-safe entry the plant reported
        as a late command ('no valid command') to ``settle_s`` after it: a release and the
        re-acquisition that follows. On two shared cores a controller can miss the 10 ms
        command timeout by itself (README, real-time limits); that is the driver doing its job,
        and a fault that is *not* about the command path is judged outside these windows."""
        out: list[tuple[float, float]] = []
        active = False
        for _, arr in self.probe.messages(ifc.DIAGNOSTICS):
            for st in arr.status:
                if st.name != PLANT:
                    continue
                # The summary names every active condition, the worst first.
                now = st.level == ERROR and 'no valid command' in st.message
                if now and not active:
                    t0 = ifc.stamp_to_s(arr.header.stamp)
                    out.append((t0 - FAILSAFE_LEAD_S, t0 + settle_s))
                active = now
        return out

    def held_near(self, target_N: float, tol: float, after_s: float,
                  max_releases: int = 1) -> tuple[float, int]:
        """Largest deviation of the clamp force from ``target_N`` after sample time
        ``after_s`` (system time), outside the fail-safe windows, and how many windows fell in
        that span; asserts at most ``max_releases`` of them and a deviation within ``tol``."""
        t, force = self.force()
        windows = [w for w in self.failsafe_windows() if w[1] > after_s]
        keep = (t >= after_s) & outside_of(t, windows)
        assert keep.sum() > 0.5 * (t >= after_s).sum(), (windows, 'too little left to judge')
        err = np.where(keep, np.abs(force - target_N), 0.0)
        i = int(np.argmax(err))
        dev = float(err[i])
        assert len(windows) <= max_releases, \
            f'{len(windows)} fail-safe releases on late commands: {windows}'
        assert dev <= tol * target_N, \
            (f'{dev:.0f} N off at {t[i] - after_s:.3f} s (force {force[i]:.0f} N); plant '
             f'{self.last_status(PLANT)}; fail-safe windows {windows}; plant ERRORs '
             f'{self.errors_since(PLANT, after_s - 1.0)}')
        return dev, len(windows)

    def plant_stall_s(self, wall_s: float, span_s: float = 0.5) -> float:
        """The longest the plant published no sample within ``span_s`` after ``wall_s``,
        beyond one period: its own loop stalled (the simulation does not advance then)."""
        t_app, _ = self.applied()
        near = t_app[(t_app > wall_s - 0.02) & (t_app < wall_s + span_s)]
        if len(near) < 2:
            return 0.0
        period = float(np.median(np.diff(t_app)))
        return max(0.0, float(np.max(np.diff(near))) - period)

    def command_trace(self, wall_s: float) -> str:
        """Commands sent and voltages applied around ``wall_s`` (for a failure's report)."""
        volts = [(round(ifc.stamp_to_s(m.header.stamp) - wall_s, 4), round(m.vector.x, 3))
                 for _, m in self.probe.messages(ifc.MOTOR_VOLTAGE)
                 if abs(ifc.stamp_to_s(m.header.stamp) - wall_s) < 0.03]
        t_app, u_app = self.applied()
        near = np.abs(t_app - wall_s) < 0.03
        return (f'commands {volts}; applied '
                f'{list(zip(np.round(t_app[near] - wall_s, 4), np.round(u_app[near], 3)))}')

    def stale_command_held(self, t_fault: float) -> float | None:
        """How long the answer the controller last gave before the fault kept acting on the
        brake: the plant steps after the sample it answered that applied it, times the period
        (simulated time: if the plant's own loop stalls meanwhile, those periods are skipped,
        not simulated, so they held nothing)."""
        volts = [(ifc.stamp_to_s(m.header.stamp), m.vector.x)
                 for t, m in self.probe.messages(ifc.MOTOR_VOLTAGE)
                 if m.header.frame_id == CONTROLLER and t < t_fault + 0.1]
        if not volts:
            return None
        t_last, u_last = volts[-1]
        t_app, u_app = self.applied()
        period = float(np.median(np.diff(t_app))) if len(t_app) > 2 else 0.0
        # The motor sample stamped t_k+1 reports the step that started at t_k.
        later = u_app[t_app > t_last]
        changed = np.flatnonzero(np.abs(later - u_last) > 1e-9)
        return float(changed[0] * period) if len(changed) else None
