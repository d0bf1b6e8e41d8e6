"""One corner in simulated time: demand player, controller and plant as the nodes run them.

Plain Python (no rclpy). The three pure cores the nodes wrap - :class:`ewb_plant.core.PlantCore`
(simulator and motor driver), :class:`ewb_controller.core.ControllerCore` (gates, alignment, the
law), :class:`ewb_controller.player.DemandPlayer` - are wired here the way a lockstep ROS run
wires them, and the fault schedule (:mod:`ewb_runtime.faults`) is applied with the same
semantics the launcher gives it:

* the cores' own ports act by the sample's time (a lying controller, a dropped, lossy, stuck or
  NaN link, bad values and stamps, a /clock jump);
* ``kill:NODE@T``: the node processes nothing stamped at or after T (a killed plant publishes
  nothing from T; the controller then finds the encoder silent in simulated time);
* ``stop:NODE@T+D``: what reached the node during the stop is processed when it resumes, in
  order (a resumed controller answers its backlog, which the plant takes as late; a stopped
  plant is invisible - simulated time does not pass while it is stopped);
* a foreign writer (``rogue-voltage``, ``rogue-demand``, ``rogue-encoder``) sends its whole
  window when the run reaches T, under its own name or the bound writer's (``spoof``): every
  sample is refused.

The result is the trace the ROS run's bag gives (:class:`ewb_sim.trace.TraceAssembler`'s rows),
both cores' reports with their simulated times, and their counters.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable

import numpy as np

from ewb_controller.base import Controller
from ewb_controller.core import Answer, ControllerCore
from ewb_controller.inputs import DemandPolicy
from ewb_controller.player import DemandPlayer
from ewb_msgs_py.names import PAD_FRAME
from ewb_plant.core import EncoderOut, PlantCore
from ewb_plant.driver import DriverConfig
from ewb_plant.friction import FrictionProfile
from ewb_plant.params import EWBParams
from ewb_runtime.faults import (FOREIGN_KINDS, Fault, clock_driven_windows, in_windows,
                                process_windows)
from ewb_runtime.status import EventLog
from ewb_runtime.timebase import ClockFollower, SimTime
from ewb_sim.metrics import Trace
from ewb_sim.runner import DIVERGENCE_FACTOR

__all__ = ['CornerLoop', 'CornerRun', 'PLANT_NAME', 'CONTROLLER_NAME', 'DEMAND_NAME',
           'ROGUE_NAME']

#: The nodes' default fully qualified names (a corner's are in its namespace).
PLANT_NAME, CONTROLLER_NAME, DEMAND_NAME = '/ewb_plant', '/ewb_controller', '/ewb_demand'
#: A foreign writer's own name (``spoof`` uses the bound writer's instead).
ROGUE_NAME = '/ewb_rogue'


@dataclasses.dataclass
class CornerRun:
    """What one corner's run left."""

    trace: Trace
    plant: EventLog
    controller: EventLog
    plant_counts: dict[str, int]
    controller_counts: dict[str, int]
    steps: int                        #: plant steps taken (a killed plant stops early)

    demand_counts: dict[str, int] = dataclasses.field(default_factory=dict)
    killed_nodes: list[str] = dataclasses.field(default_factory=list)

    def onsets(self) -> dict[str, float]:
        """First ERROR time of every condition, keyed ``plant:<key>`` / ``controller:<key>``."""
        out = {f'plant:{k}': v for k, v in self.plant.onsets.items()}
        out.update({f'controller:{k}': v for k, v in self.controller.onsets.items()})
        return out

    def role_counts(self) -> dict[str, dict[str, int]]:
        return {'plant': self.plant_counts, 'controller': self.controller_counts,
                'demand': self.demand_counts}

    def killed(self) -> list[str]:
        return list(self.killed_nodes)


class CornerLoop:
    """One corner's lockstep loop, offline (see the module docstring).

    Parameters
    ----------
    plant_params, design_params : EWBParams
        The plant's parameters and the law's design values.
    law : Controller
        A fresh law.
    pad_mu : FrictionProfile
        mu_p(t).
    screw_efficiency : float
        eta_p.
    demand : callable
        The demand profile (N at s).
    period_s : float
        The control period.
    faults : iterable of Fault
        This corner's schedule.
    seed : int
        The schedule's seed.
    driver, policy :
        The driver's supervision settings; the stale-demand policy.
    encoder_timeout_s : float
        The controller's encoder timeout.
    supply_measurement : bool
        The law saturates at the measured supply.
    lookahead_s : float
        How far ahead of the plant the demand player publishes.
    names : tuple of str
        Fully qualified names of plant, controller, demand player.
    """

    def __init__(self, plant_params: EWBParams, design_params: EWBParams, law: Controller,
                 pad_mu: FrictionProfile, screw_efficiency: float,
                 demand: Callable[[float], float], period_s: float,
                 faults: Iterable[Fault] = (), seed: int = 0,
                 driver: DriverConfig | None = None, policy: DemandPolicy | None = None,
                 encoder_timeout_s: float = 0.05, supply_measurement: bool = False,
                 lookahead_s: float = 0.02, max_catch_up_s: float = 1.0,
                 clock_period_s: float = 0.005,
                 names: tuple[str, str, str] = (PLANT_NAME, CONTROLLER_NAME, DEMAND_NAME),
                 stop_on_divergence: bool = True) -> None:
        #: Stop the run once it diverges, as the paper's runner does: |F_N| above
        #: DIVERGENCE_FACTOR x the largest demand so far, or a non-finite state (a ROS run goes
        #: on, the driver's guard bounds it: compare only runs that do not diverge).
        self.stop_on_divergence = stop_on_divergence
        self.faults = list(faults)
        self.names = names
        self.period_s = float(period_s)
        self.period_ns = int(round(self.period_s * 1e9))
        self.plant_log, self.controller_log = EventLog(), EventLog()
        self.plant = PlantCore(plant_params, driver or DriverConfig(), pad_mu, screw_efficiency,
                               self.period_s, self.plant_log, names[1], self.faults, seed,
                               clock_period_s)
        self.clock_step_ns = int(round(clock_period_s * 1e9))
        self.time = SimTime(self.period_s)
        self.controller = ControllerCore(
            law, design_params, self.time, self.controller_log, self.period_s, names[0],
            names[2], policy, encoder_timeout_s, supply_measurement, self.faults)
        self.player = DemandPlayer(demand, self.period_s, self.faults, seed)
        self.follower = ClockFollower(self.period_ns, int(round(lookahead_s * 1e9)),
                                      int(round(max_catch_up_s * 1e9)))
        #: Periods the player has to publish but has not yet (it holds, or is stopped).
        self._player_due: list[int] = []
        windows = {n: process_windows(self.faults, n) for n in ('plant', 'controller', 'demand')}
        self.kill = {n: w[0] for n, w in windows.items()}
        self.stops = {n: w[1] for n, w in windows.items()}
        #: What reached the controller and waits for it to run: ('demand', stamp, seq, value)
        #: or ('encoder', EncoderIn), in arrival order.
        self._inbox: list[tuple[Any, ...]] = []
        self._late_clocks: list[int] = []
        self._ticked_ns = -self.period_ns
        self._seq = {'encoder': 0, 'command': 0, 'demand': 0}
        self._rogue_seq = {'command': 0, 'demand': 0, 'encoder': 0}
        self._rogues_sent: set[int] = set()
        self.demand_published: list[tuple[int, float]] = []
        self._clock_driven = clock_driven_windows(self.faults)
        #: Per published row (true time): what the bag would hold.
        self.rows: list[dict[str, float]] = []
        self._rows_by_stamp: dict[int, dict[str, float]] = {}

    # -- who runs when --------------------------------------------------------------------------
    def _killed(self, node: str, t_ns: int) -> bool:
        k = self.kill[node]
        return k is not None and t_ns >= k

    def _stopped(self, node: str, t_ns: int) -> bool:
        return any(a <= t_ns < b for a, b in self.stops[node])

    def _held(self, node: str, t_ns: int, now_ns: int) -> bool:
        """A node that holds at T (to be stopped there) sends nothing stamped from T until the
        run reaches the end of its stop."""
        return any(a <= t_ns and now_ns < b for a, b in self.stops[node])

    # -- the controller's time ------------------------------------------------------------------
    def _advance(self, stamp_ns: int) -> None:
        """The controller's time reaches ``stamp_ns``: silence and the demand judged at every
        period on the way."""
        while self._ticked_ns + self.period_ns <= stamp_ns:
            self._ticked_ns += self.period_ns
            self.time.advance(self.time.grid_time(self._ticked_ns))
            self.controller.tick()

    # -- links ----------------------------------------------------------------------------------
    def _clock(self, clock_ns: int, now_ns: int) -> None:
        """A /clock sample reaches the player (which runs ``lookahead`` ahead of it)."""
        if self._killed('demand', now_ns) or self._stopped('demand', now_ns):
            self._late_clocks.append(clock_ns)
            return
        for c in [*self._late_clocks, clock_ns]:
            periods, jump, _ = self.follower.advance(c)
            if jump is not None:
                self.player.counts['clock_jumps'] = self.follower.jumps
            self._player_due.extend(periods)
        self._late_clocks = []
        self._publish_demands(now_ns)

    def _publish_demands(self, now_ns: int) -> None:
        """The player publishes what it is due, but nothing from the instant it holds at (to
        be stopped or killed there) until the run has got past its stop."""
        while self._player_due:
            t = self._player_due[0]
            if self._killed('demand', t) or self._held('demand', t, now_ns):
                return
            self._player_due.pop(0)
            for stamp, value in self.player.samples(t):
                self._seq['demand'] += 1
                self.demand_published.append((stamp, value))
                self._to_controller(now_ns, ('demand', stamp, self._seq['demand'], value))

    def _to_controller(self, now_ns: int, message: tuple[Any, ...]) -> None:
        if not self._killed('controller', now_ns):
            self._inbox.append(message)

    def _run_controller(self, now_ns: int) -> list[Answer]:
        """A running controller takes what reached it: the demands, then acts on the encoder
        samples in order (a lockstep controller answers a sample once its demand is there)."""
        if self._killed('controller', now_ns) or self._stopped('controller', now_ns):
            return []
        inbox, self._inbox = self._inbox, []
        items = []
        for m in inbox:
            if m[0] == 'demand':
                name = m[4] if len(m) > 4 else self.names[2]
                self.controller.on_demand(m[1], name, m[2], m[3])
            elif m[0] == 'force':
                self.controller.on_force(m[1], PAD_FRAME, m[2])     # as the plant tags it
            elif m[0] == 'supply':
                self.controller.on_supply(m[1], self.names[0], m[2])
            else:
                e = m[1]
                name = m[3] if len(m) > 3 else self.names[0]
                item = self.controller.on_encoder(
                    e.stamp_ns, name, m[2], ('ewb_motor',), (e.motor_angle_rad,),
                    (e.motor_rate_rad_s,))
                if item is not None:
                    items.append(item)
        answers = []
        for item in items:
            answer = self.controller.process(item, self._advance)
            if answer is None:
                continue
            self.controller.published()
            if answer.output is not None:
                row = self._rows_by_stamp.get(answer.stamp_ns)
                if row is not None:
                    row['mu_hat'] = answer.output.pad_mu_hat
                    row['force_hat_N'] = answer.output.clamp_force_hat_N
                    row['acted_demand_N'] = answer.demand_N
            answers.append(answer)
        return answers

    def _rogues(self, t_ns: int) -> None:
        """A foreign writer sends its whole window once the run reaches its start."""
        for i, f in enumerate(self.faults):
            if f.kind not in FOREIGN_KINDS or i in self._rogues_sent or t_ns < f.start_ns:
                continue
            self._rogues_sent.add(i)
            end = f.end_ns if f.end_ns is not None else f.start_ns + self.period_ns
            link = f.target
            bound = {'command': self.names[1], 'demand': self.names[2], 'encoder': self.names[0]}
            name = bound[link] if f.spoof else ROGUE_NAME
            for stamp in range(f.start_ns, end, self.period_ns):
                self._rogue_seq[link] += 1
                seq = self._rogue_seq[link]
                if link == 'command':
                    self.plant.on_command(stamp, name, seq, f.value, False, self.plant.t_s)
                elif link == 'demand':
                    self._to_controller(t_ns, ('demand', stamp, seq, f.value, name))
                else:
                    self._to_controller(t_ns, ('encoder', EncoderOut(stamp, f.value, 0.0), seq,
                                               name))
            if link != 'command':
                self._run_controller(t_ns - self.period_ns)

    # -- the run --------------------------------------------------------------------------------
    def run(self, steps: int) -> CornerRun:
        plant = self.plant
        ctrl_aux = self.controller.aux
        plant_steps = 0
        peak = 0.0
        self.diverged = False
        killed_at = None
        for k in range(steps):
            t_ns = k * self.period_ns
            if self._killed('plant', t_ns):
                # No plant: simulated time goes on for the controller (the launcher's /clock,
                # a step at a time from the plant's death).
                if killed_at is None:
                    killed_at = k
                    kill_ns = t_ns
                if t_ns > kill_ns and (t_ns - kill_ns) % self.clock_step_ns == 0:
                    self._clock(t_ns, t_ns)
                self._publish_demands(t_ns)
                self._run_controller(t_ns)
                if not self._killed('controller', t_ns) and \
                        not self._stopped('controller', t_ns):
                    self._advance(t_ns)
                continue
            self._publish_demands(t_ns)
            self._rogues(t_ns)
            out = plant.outputs()
            self._row(out)
            if out.clock_ns is not None:
                self._clock(out.clock_ns, t_ns)
            for e in out.encoder:
                self._seq['encoder'] += 1
                self._to_controller(t_ns, ('encoder', e, self._seq['encoder']))
            if 'force' in ctrl_aux:
                self._to_controller(t_ns, ('force', out.t_ns, out.clamp_force_N))
            if 'supply' in ctrl_aux:
                self._to_controller(t_ns, ('supply', out.t_ns, out.supply_voltage_V))
            answers = self._run_controller(t_ns)
            if in_windows(self._clock_driven, t_ns) and not self._killed('controller', t_ns) \
                    and not self._stopped('controller', t_ns):
                self._advance(t_ns)
            now = plant.t_s
            for a in answers:
                self._seq['command'] += 1
                plant.on_command(a.stamp_ns, self.names[1], self._seq['command'],
                                 0.0 if a.voltage_V is None else a.voltage_V,
                                 a.voltage_V is None, now)
            sample = plant.step(now)
            plant_steps += 1
            self.rows[-1].update(voltage_V=sample.voltage_applied_V,
                                 energy_J=sample.step_energy_J, mu_true=sample.pad_mu)
            peak = max(peak, abs(self.rows[-1]['demand_published_N']))
            limit = DIVERGENCE_FACTOR * peak
            if self.stop_on_divergence and (
                    not np.all(np.isfinite(plant.sim.state))
                    or (limit > 0 and abs(plant.sim.clamp_force_N) > limit)):
                self.diverged = True
                break
        if killed_at is None and plant_steps == steps and not self.diverged:
            # The plant's last sample after its last step: published and answered, no row.
            t_ns = steps * self.period_ns
            self._publish_demands(t_ns)
            out = plant.outputs()
            if out.clock_ns is not None:
                self._clock(out.clock_ns, t_ns)
            for e in out.encoder:
                self._seq['encoder'] += 1
                self._to_controller(t_ns, ('encoder', e, self._seq['encoder']))
            for a in self._run_controller(t_ns):
                self._seq['command'] += 1
                plant.on_command(a.stamp_ns, self.names[1], self._seq['command'],
                                 0.0 if a.voltage_V is None else a.voltage_V,
                                 a.voltage_V is None, plant.t_s)
        # The last sample of a killed plant has no following report (its step's voltage and
        # energy went out with the sample it never published): no row, as in its bag.
        rows = plant_steps - 1 if killed_at is not None and plant_steps else plant_steps
        return self._result(rows, plant_steps)

    # -- the trace ------------------------------------------------------------------------------
    def _row(self, out: Any) -> None:
        x = self.plant.sim.state
        row = {'t_ns': out.t_ns, 'clamp_force_N': out.clamp_force_N,
               'demand_published_N': self.player.profile(out.t_ns * 1e-9),
               'motor_angle_rad': float(x[2]), 'motor_rate_rad_s': float(x[3]),
               'current_A': out.current_A, 'mu_hat': math.nan, 'force_hat_N': math.nan,
               'acted_demand_N': math.nan}
        self.rows.append(row)
        self._rows_by_stamp[out.t_ns] = row

    def _result(self, n_rows: int, steps: int) -> CornerRun:
        rows = self.rows[:n_rows]
        published = sorted(dict(reversed(self.demand_published)).items()) \
            if self.demand_published else []
        stamps = [s for s, _ in published]
        t, demand = [], []
        for r in rows:
            acted = r['acted_demand_N']
            if math.isfinite(acted):
                demand.append(acted)
            else:
                i = int(np.searchsorted(stamps, r['t_ns'], side='right')) - 1
                demand.append(published[i][1] if i >= 0 else math.nan)
            t.append(r['t_ns'] * 1e-9)
        col = {name: np.array([r.get(name, math.nan) for r in rows], dtype=float)
               for name in ('clamp_force_N', 'voltage_V', 'motor_angle_rad',
                            'motor_rate_rad_s', 'current_A', 'mu_true', 'mu_hat', 'energy_J',
                            'force_hat_N')}
        trace = Trace(t=np.array(t, dtype=float) - (t[0] if t else 0.0),
                      demand_N=np.array(demand, dtype=float),
                      clamp_force_N=col['clamp_force_N'], voltage_V=col['voltage_V'],
                      motor_angle_rad=col['motor_angle_rad'],
                      motor_rate_rad_s=col['motor_rate_rad_s'], current_A=col['current_A'],
                      mu_true=col['mu_true'], mu_hat=col['mu_hat'], energy_J=col['energy_J'],
                      diverged=self.diverged, clamp_force_hat_N=col['force_hat_N'])
        return CornerRun(trace, self.plant_log, self.controller_log, dict(self.plant.counts),
                         dict(self.controller.counts), steps, dict(self.player.counts),
                         sorted(n for n, k in self.kill.items() if k is not None))
