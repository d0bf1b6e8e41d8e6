"""A run's trace from the messages a ROS run leaves (a bag, or what a collector took), and an
offline run's trace with the law's clamp-force estimate (:func:`run_keeping_estimates`).

Row k of a corner pairs the plant's ground truth at t_k (``ewb/clamp_force``, stamped with the
sample's true time whatever the encoder's stamp says under a fault) with the encoder sample of
that stamp, the controller's answer to it, and the plant's report of the step that followed
(applied voltage, its energy, the mu it used), exactly as the offline runner records it
(:mod:`ewb_sim.corner`). The demand column is the demand the controller tracked
(``ewb/clamp_force_estimate``'s ``force.y``), or where it gave no estimate the player's demand
in force. Input is serialized CDR per resolved topic name,
in the order a recorder logged it - which is not causal order: a recorder starved of CPU logs
each topic's samples when its own DDS thread gets to them (seen: a command logged 274 ms after
the sample that followed it, four corners on two cores). Rows are therefore paired by stamp and
completed only once ``WINDOW`` later encoder samples have been logged (the control QoS keeps 5 s
of history, so nothing older can still arrive); memory stays bounded however long the run.
Plain Python and numpy: no rclpy.
"""

from __future__ import annotations

import bisect
import collections
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import numpy as np

from ewb_controller.base import ControlOutput, Controller, Measurement
from ewb_msgs_py import cdr
from ewb_msgs_py.names import (CLAMP_FORCE, CLAMP_FORCE_DEMAND, CLAMP_FORCE_ESTIMATE, ENCODER,
                               MOTOR_VOLTAGE, PAD_MU, PAD_MU_ESTIMATE, PLANT_MOTOR,
                               corner_of_topic, relative_topic)
from ewb_msgs_py.names import is_decline
from ewb_sim.metrics import TRACE_COLUMNS, Trace

if TYPE_CHECKING:
    from ewb_sim.spec import RunSpec

__all__ = ['TraceAssembler', 'traces_from_messages', 'WINDOW', 'MemorySink', 'SpoolSink',
           'run_keeping_estimates']

#: A row is final once this many later encoder samples have been logged (5 s at 1 kHz, the
#: depth of the control topics' history).
WINDOW = 5000

_NAN3 = (math.nan, math.nan, math.nan)


class MemorySink:
    """Completed rows kept in memory (short runs, tests)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []
        self.energy: list[float] = []
        self.force_hat: list[float] = []

    def append(self, row: tuple[float, ...], energy: float, force_hat: float) -> None:
        self.rows.append(row)
        self.energy.append(energy)
        self.force_hat.append(force_hat)

    def __len__(self) -> int:
        return len(self.rows)

    def trace(self, steps: int | None) -> Trace:
        rows = self.rows[:steps] if steps is not None else self.rows
        trace = Trace.from_rows(rows or np.zeros((0, len(TRACE_COLUMNS))),
                                self.energy[:len(rows)])
        trace.clamp_force_hat_N = np.asarray(self.force_hat[:len(rows)], dtype=float)
        return trace


class SpoolSink:
    """Completed rows appended to a binary file (float64, the trace columns, then the step's
    energy and F_N-hat) and read back memory-mapped: a run of any length costs no memory while it
    lasts."""

    WIDTH = len(TRACE_COLUMNS) + 2

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fh = open(self.path, 'wb')
        self._buf: list[tuple[float, ...]] = []
        self.n = 0

    def append(self, row: tuple[float, ...], energy: float, force_hat: float) -> None:
        self._buf.append((*row, energy, force_hat))
        self.n += 1
        if len(self._buf) >= 4096:
            self._flush()

    def _flush(self) -> None:
        if self._buf:
            self._fh.write(np.asarray(self._buf, dtype=np.float64).tobytes())
            self._buf.clear()

    def __len__(self) -> int:
        return self.n

    def trace(self, steps: int | None) -> Trace:
        self._flush()
        self._fh.flush()
        n = self.n if steps is None else min(self.n, steps)
        if n == 0:
            return Trace.from_rows(np.zeros((0, len(TRACE_COLUMNS))), [])
        data = np.memmap(self.path, dtype=np.float64, mode='r', shape=(self.n, self.WIDTH))[:n]
        c = {name: data[:, i] for i, name in enumerate(TRACE_COLUMNS)}
        return Trace(t=c['t'], demand_N=c['demand_N'], clamp_force_N=c['clamp_force_N'],
                     voltage_V=c['voltage_V'], motor_angle_rad=c['motor_angle_rad'],
                     motor_rate_rad_s=c['motor_rate_rad_s'], current_A=c['current_A'],
                     mu_true=c['mu_true'], mu_hat=c['mu_hat'], energy_J=data[:, -2],
                     clamp_force_hat_N=data[:, -1])

    def close(self) -> None:
        self._fh.close()


class _Corner:
    def __init__(self, sink: MemorySink | SpoolSink) -> None:
        self.encoder: dict[int, tuple[float, float]] = {}
        self.encoder_source: str | None = None      #: the first writer: the plant
        self.force: dict[int, float] = {}
        self.mu: dict[int, float] = {}
        self.motor: dict[int, tuple[float, float, float]] = {}
        self.volt: dict[int, float] = {}
        self.mu_hat: dict[int, float] = {}
        self.tracked: dict[int, float] = {}
        self.force_hat: dict[int, float] = {}
        self.demands: collections.deque[tuple[int, float]] = collections.deque()
        self.order: collections.deque[int] = collections.deque()   # stamps not yet rows
        self.t0: int | None = None
        self.demand = math.nan
        self.sink = sink
        self.answered = 0
        self.estimates = False        # F_N-hat logged: the trace has the optional column

    def row(self, k_stamp: int, next_stamp: int) -> None:
        theta, omega = self.encoder.pop(k_stamp, (math.nan, math.nan))
        while self.demands and self.demands[0][0] <= k_stamp:
            self.demand = self.demands.popleft()[1]
        tracked = self.tracked.pop(k_stamp, math.nan)
        current, _, _ = self.motor.pop(k_stamp, _NAN3)
        _, applied, step_energy = self.motor.get(next_stamp, _NAN3)
        volt = self.volt.pop(k_stamp, math.nan)
        self.answered += math.isfinite(volt)
        t0 = self.t0 if self.t0 is not None else k_stamp
        self.sink.append(((k_stamp - t0) * 1e-9,
                          tracked if math.isfinite(tracked) else self.demand,
                          self.force.pop(k_stamp, math.nan),
                          applied if math.isfinite(applied) else volt, theta, omega, current,
                          self.mu.get(next_stamp, math.nan), self.mu_hat.pop(k_stamp, math.nan)),
                         step_energy, self.force_hat.pop(k_stamp, math.nan))
        self.mu.pop(k_stamp, None)


class TraceAssembler:
    """Feed ``(topic, cdr bytes)`` in arrival order; :meth:`traces` gives one Trace per corner."""

    def __init__(self, window: int = WINDOW, spool_dir: Path | None = None) -> None:
        """``spool_dir``: rows go to a file per corner there (long runs), else to memory."""
        self.window = window
        self.spool_dir = spool_dir
        self.corners: dict[str, _Corner] = {}

    def _sink(self, corner: str) -> MemorySink | SpoolSink:
        if self.spool_dir is None:
            return MemorySink()
        return SpoolSink(self.spool_dir / f'.trace_{corner or "corner"}.f64')

    def add(self, topic: str, data: bytes) -> None:
        try:
            rel = relative_topic(topic)
        except KeyError:
            return
        if rel.startswith('/'):
            return                                      # /diagnostics, /clock: no corner's
        name = corner_of_topic(topic)
        c = self.corners.get(name)
        if c is None:
            c = self.corners[name] = _Corner(self._sink(name))
        if rel == ENCODER:
            t, source, names, pos, vel = cdr.decode_encoder(data)
            if c.encoder_source is None:
                c.encoder_source = source
            # The plant's samples: not the end marker, nor a repeat, nor a second writer's
            # (one under the plant's own name cannot be told apart in a bag: its angle shows).
            if pos and vel and source == c.encoder_source:
                c.encoder.setdefault(t, (pos[0], vel[0]))
        elif rel == CLAMP_FORCE:
            t, _, fz, _ = cdr.decode_wrench(data)
            if t in c.force:
                return
            if c.t0 is None:
                c.t0 = t
            c.force[t] = fz
            c.order.append(t)
            while len(c.order) > self.window + 1:
                c.row(c.order.popleft(), c.order[0])
        elif rel == CLAMP_FORCE_ESTIMATE:
            t, _, _, tracked, fz = cdr.decode_wrench_force(data)
            c.tracked[t] = tracked
            c.force_hat[t] = fz
            c.estimates = True
        elif rel == PAD_MU:
            t, _, x, _, _ = cdr.decode_vector3(data)
            c.mu[t] = x
        elif rel == PLANT_MOTOR:
            t, _, x, y, z = cdr.decode_vector3(data)
            c.motor[t] = (x, y, z)
        elif rel == MOTOR_VOLTAGE:
            t, _, x, y, _ = cdr.decode_vector3(data)
            if not is_decline(y):
                c.volt.setdefault(t, x)                 # the answer, not a later repeat
        elif rel == PAD_MU_ESTIMATE:
            t, _, x, _, _ = cdr.decode_vector3(data)
            c.mu_hat[t] = x
        elif rel == CLAMP_FORCE_DEMAND:
            t, _, fz, _ = cdr.decode_wrench(data)
            if not c.demands or t > c.demands[-1][0]:
                c.demands.append((t, fz))
            else:
                # Logged out of stamp order: a reliable reader's repair of a lost sample
                # arrives after the samples behind it, which were received (and logged, by
                # reception time) first. Seen: 25 demands of a lockstep run repaired after
                # the 26th - dropping them held the 25 rows at the previous demand.
                i = bisect.bisect_left(c.demands, (t, -math.inf))
                if i == len(c.demands) or c.demands[i][0] != t:
                    c.demands.insert(i, (t, fz))

    def traces(self, steps: int | None = None) -> dict[str, Trace]:
        """The finished trace of every corner (``''`` without namespace); ``steps`` caps rows.

        The last encoder sample has no following step, so it makes no row.
        """
        out = {}
        for name, c in self.corners.items():
            while len(c.order) > 1 and (steps is None or len(c.sink) < steps):
                c.row(c.order.popleft(), c.order[0])
            trace = out[name] = c.sink.trace(steps)
            if not c.estimates:
                trace.clamp_force_hat_N = None
        return out

    def answered(self, corner: str = '') -> int:
        c = self.corners.get(corner)
        return c.answered if c else 0


def traces_from_messages(messages: Iterable[tuple[str, bytes]],
                         steps: int | None = None) -> dict[str, Trace]:
    """One Trace per corner from ``(resolved topic, cdr bytes)`` in arrival order."""
    asm = TraceAssembler()
    for topic, data in messages:
        asm.add(topic, data)
    return asm.traces(steps)


class _EstimateTap:
    """A law passed through unchanged that keeps the F_N-hat of each answer: the runner's
    trace keeps the law's mu-hat, not its clamp-force estimate."""

    def __init__(self, law: Controller) -> None:
        self.law = law
        self.name, self.needs, self.config = law.name, law.needs, law.config
        self.clamp_force_hat_N: list[float] = []

    def reset(self) -> None:
        self.law.reset()
        self.clamp_force_hat_N.clear()

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> ControlOutput:
        out = self.law.update(t_s, measurement, demand_N)
        self.clamp_force_hat_N.append(out.clamp_force_hat_N)
        return out

    def hold_voltage(self, measurement: Measurement) -> float:
        return self.law.hold_voltage(measurement)

    def reconfigure(self, config: Any) -> Controller:
        return self.law.reconfigure(config)


def run_keeping_estimates(spec: 'RunSpec') -> Trace:
    """:func:`ewb_sim.spec.run_spec`, with the law's F_N-hat of every period in the trace's
    ``clamp_force_hat_N`` (an open-loop run has no law: None)."""
    from ewb_controller.demand_profiles import parse_demand_profile
    from ewb_sim.runner import simulate
    from ewb_sim.spec import run_spec
    if spec.voltage_profile is not None:
        return run_spec(spec)
    params = spec.params()
    law = _EstimateTap(spec.make_controller(params))
    trace = simulate(spec.make_plant(params), law, parse_demand_profile(spec.demand_profile),
                     spec.scenario())
    trace.clamp_force_hat_N = np.asarray(law.clamp_force_hat_N, dtype=float)
    return trace
