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
from ros_support import NodeProcess, Probe, all_finite, status_values

ERROR = b'\x02'
TOPICS = (ifc.ENCODER, ifc.CLAMP_FORCE, ifc.PLANT_MOTOR, ifc.MOTOR_VOLTAGE,
          ifc.CLAMP_FORCE_DEMAND, ifc.PAD_MU_ESTIMATE, ifc.CLAMP_FORCE_ESTIMATE, ifc.PAD_MU,
          ifc.DIAGNOSTICS)
PLANT, CONTROLLER, DEMAND = '/ewb_plant', '/ewb_controller', '/ewb_demand'
#: SCHED_FIFO for the loop as ewb-bringup asks it (CI runs as root; elsewhere nodes warn).
PRIORITY = 50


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
        rt = {'realtime_priority': PRIORITY} if mode == 'realtime' else {}
        env, prefix = env or {}, prefix or {}
        params = {
            'plant': ('ewb-plant', {'pad_mu': pad_mu, 'mode': mode, **rt, **(plant or {})}),
            'controller': ('ewb-controller', {'mode': mode, **rt, **(controller or {})}),
            'demand': ('ewb-demand', {'profile': demand, 'mode': mode,
                                      'rate_hz': 50.0 if mode == 'realtime' else 1000.0,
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

    def stale_command_held(self, t_fault: float) -> float | None:
        """From the sample the controller last answered before the fault to the first step
        the plant's driver did not apply that answer (its fail-safe), in sample time."""
        volts = [(ifc.stamp_to_s(m.header.stamp), m.vector.x)
                 for t, m in self.probe.messages(ifc.MOTOR_VOLTAGE)
                 if m.header.frame_id == CONTROLLER and t < t_fault + 0.1]
        if not volts:
            return None
        t_last, u_last = volts[-1]
        t_app, u_app = self.applied()
        # The motor sample stamped t_k+1 reports the step that started at t_k.
        period = float(np.median(np.diff(t_app))) if len(t_app) > 2 else 0.0
        after = np.flatnonzero((t_app > t_last) & (np.abs(u_app - u_last) > 1e-9))
        return float(t_app[after[0]] - period - t_last) if len(after) else None
