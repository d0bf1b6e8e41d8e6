"""The vehicle's EWB corner as the ROS nodes run it: the plant's and the controller's pure cores
(:class:`ewb_plant.core.PlantCore`, :class:`ewb_controller.core.ControllerCore`) wired in
lockstep, with the demand coming from the anti-lock law instead of a demand player.

Plain Python (no rclpy). One :meth:`SupervisedCorner.step` is one control period of a lockstep
run of ``ewb-vehicle`` (the four plants), ``ewb-abs`` and four unchanged ``ewb-controller``
nodes:

* the plant's samples of t_k were published at the end of the previous period (at t_0 when
  the corner was built), as the vehicle node publishes a period's samples once the step before
  it is done;
* the anti-lock law's demand stamped t_k reaches the controller (its writer, ``ewb-abs``,
  stamps each demand with the time it applies from);
* the controller judges the encoder samples, acts on each once its demand is there and
  answers (a command or a decline); the plant takes the answers;
* the plant's driver decides the voltage and the model steps to t_k+1.

Corner faults of the schedule (:mod:`ewb_runtime.faults`) act with the lockstep launcher's
semantics: the cores' own ports by the sample's time (``lie``, ``nan-encoder``, ``loss`` and
``bad-stamp`` of the encoder, ``drop``/``loss`` of commands), ``kill:controller@T`` - the
controller processes nothing stamped at or after T (the plant's driver times out and releases)
- and ``stop:controller@T+D`` - what reached it meanwhile is processed when it resumes, in
order, and the plant takes the backlog's answers as late. Faults that need a demand player, a
plant of their own or the controller's time to follow ``/clock`` are not vehicle corner faults
(:func:`check_vehicle_faults`).
"""

from __future__ import annotations

import math
from typing import Any, Iterable

from ewb_controller.base import Controller
from ewb_controller.core import Answer, ControllerCore, EncoderIn
from ewb_controller.inputs import DemandPolicy
from ewb_msgs_py.names import MOTOR_JOINT, PAD_FRAME, topic_in
from ewb_plant.core import PlantCore, PlantOutputs
from ewb_plant.driver import DriverConfig
from ewb_plant.friction import ConstantMu
from ewb_plant.params import EWBParams
from ewb_runtime.faults import Fault, FaultError, process_windows
from ewb_runtime.status import EventLog
from ewb_runtime.timebase import SimTime

__all__ = ['SupervisedCorner', 'check_vehicle_faults', 'VEHICLE_FAULT_KINDS', 'ABS_NAME',
           'corner_names']

#: The anti-lock node's fully qualified name: the writer of every corner's demand.
ABS_NAME = '/ewb_abs'
#: Fault kinds a vehicle corner takes, and on what.
VEHICLE_FAULT_KINDS = {'kill': ('controller',), 'stop': ('controller',), 'lie': ('command',),
                       'nan-encoder': ('encoder',), 'loss': ('encoder', 'command'),
                       'bad-stamp': ('encoder',), 'drop': ('command',)}


def corner_names(corner: str) -> tuple[str, str]:
    """(plant, controller) fully qualified names in the corner's namespace."""
    return topic_in(corner, 'ewb_plant'), topic_in(corner, 'ewb_controller')


def check_vehicle_faults(faults: Iterable[Fault], corners: Iterable[str]) -> None:
    """FaultError naming the first fault that is not a vehicle corner fault, or whose corner
    is not one of ``corners`` (no corner: every corner)."""
    known = tuple(corners)
    for f in faults:
        targets = VEHICLE_FAULT_KINDS.get(f.kind)
        if targets is None or f.target not in targets:
            kinds = ', '.join(f'{k}:{"|".join(t)}' if k in ('kill', 'stop', 'loss') else k
                              for k, t in VEHICLE_FAULT_KINDS.items())
            raise FaultError(f'fault {str(f)!r}: not a vehicle corner fault (the vehicle '
                             f'takes {kinds}; the demand comes from the ABS, the plants live '
                             'in the vehicle node)')
        if f.corner and f.corner not in known:
            raise FaultError(f'fault {str(f)!r}: corner {f.corner!r} is not one of '
                             f'{", ".join(known)}')


class SupervisedCorner:
    """One EWB corner through the nodes' cores (module docstring); the vehicle loop's
    :class:`~ewb_vehicle.corners.Corner`.

    Parameters
    ----------
    params : EWBParams
        The plant's parameters; the law is designed on them (mu_c, eta_c of the file).
    law : Controller
        A fresh law.
    pad_mu : float
        This corner's true pad friction mu_p.
    screw_efficiency : float
        This corner's true eta_p.
    period_s : float
        The control period.
    corner : str
        The corner's namespace (fl, fr, rl, rr): the nodes' names the cores bind to.
    faults : iterable of Fault
        This corner's schedule (already checked by :func:`check_vehicle_faults`).
    seed : int
        The schedule's seed.
    driver, policy :
        The motor driver's supervision settings; the controller's stale-demand policy.
    encoder_timeout_s : float
        The controller's encoder timeout.
    """

    def __init__(self, params: EWBParams, law: Controller, pad_mu: float,
                 screw_efficiency: float, period_s: float, corner: str = '',
                 faults: Iterable[Fault] = (), seed: int = 0,
                 driver: DriverConfig | None = None, policy: DemandPolicy | None = None,
                 encoder_timeout_s: float = 0.05) -> None:
        self.corner = corner
        self.faults = list(faults)
        self.period_s = float(period_s)
        self.period_ns = int(round(self.period_s * 1e9))
        self.plant_name, self.controller_name = corner_names(corner)
        self.plant_log, self.controller_log = EventLog(), EventLog()
        self.plant = PlantCore(params, driver or DriverConfig(), ConstantMu(float(pad_mu)),
                               screw_efficiency, self.period_s, self.plant_log,
                               self.controller_name, self.faults, seed)
        self.time = SimTime(self.period_s)
        self.controller = ControllerCore(law, params, self.time, self.controller_log,
                                         self.period_s, self.plant_name, ABS_NAME, policy,
                                         encoder_timeout_s, False, self.faults)
        kill, stops = process_windows(self.faults, 'controller')
        self._kill_ns, self._stops = kill, stops
        #: What reached the controller and waits for it to run, in arrival order.
        self._inbox: list[tuple[Any, ...]] = []
        self._ticked_ns = -self.period_ns
        self._seq = {'encoder': 0, 'command': 0, 'demand': 0}
        self.voltage_V = math.nan
        self._publish()

    # -- what the vehicle loop reads ------------------------------------------------------------
    def _publish(self) -> None:
        """The plant's samples of its current period, as the vehicle node publishes them."""
        out = self.outputs = self.plant.outputs()
        self.clamp_force_N = out.clamp_force_N
        self.brake_force_N = out.brake_force_N

    @property
    def killed(self) -> bool:
        return self._kill_ns is not None

    # -- who runs when --------------------------------------------------------------------------
    def _dead(self, t_ns: int) -> bool:
        return self._kill_ns is not None and t_ns >= self._kill_ns

    def _stopped(self, t_ns: int) -> bool:
        return any(a <= t_ns < b for a, b in self._stops)

    def _advance(self, stamp_ns: int) -> None:
        """The controller's time reaches ``stamp_ns``: silence and the demand judged at every
        period on the way (as its lockstep pacer does)."""
        while self._ticked_ns + self.period_ns <= stamp_ns:
            self._ticked_ns += self.period_ns
            self.time.advance(self.time.grid_time(self._ticked_ns))
            self.controller.tick()

    def _to_controller(self, t_ns: int, message: tuple[Any, ...]) -> None:
        if not self._dead(t_ns):
            self._inbox.append(message)

    def _run_controller(self, t_ns: int) -> list[Answer]:
        """A running controller takes what reached it, then acts on the encoder samples in
        order (each once its demand is there: it is, the law's demand came first)."""
        if self._dead(t_ns) or self._stopped(t_ns):
            return []
        ctrl = self.controller
        inbox, self._inbox = self._inbox, []
        items: list[EncoderIn] = []
        for m in inbox:
            if m[0] == 'demand':
                ctrl.on_demand(m[1], ABS_NAME, m[2], m[3])
            elif m[0] == 'force':
                ctrl.on_force(m[1], PAD_FRAME, m[2])     # as the plant tags it
            else:
                e = m[1]
                item = ctrl.on_encoder(e.stamp_ns, self.plant_name, m[2], (MOTOR_JOINT,),
                                       (e.motor_angle_rad,), (e.motor_rate_rad_s,))
                if item is not None:
                    items.append(item)
        answers = []
        for item in items:
            answer = ctrl.process(item, self._advance)
            if answer is not None:
                ctrl.published()
                answers.append(answer)
        return answers

    # -- one period -----------------------------------------------------------------------------
    def _answer(self, demand_N: float) -> None:
        """The law's demand for the current period and the samples published for it reach the
        controller; its answers reach the plant."""
        plant = self.plant
        t_ns = plant.t_ns
        out: PlantOutputs = self.outputs
        self._seq['demand'] += 1
        self._to_controller(t_ns, ('demand', t_ns, self._seq['demand'], float(demand_N)))
        for e in out.encoder:
            self._seq['encoder'] += 1
            self._to_controller(t_ns, ('encoder', e, self._seq['encoder']))
        if 'force' in self.controller.aux:
            self._to_controller(t_ns, ('force', t_ns, out.clamp_force_N))
        now = plant.t_s
        for a in self._run_controller(t_ns):
            self._seq['command'] += 1
            plant.on_command(a.stamp_ns, self.controller_name, self._seq['command'],
                             0.0 if a.voltage_V is None else a.voltage_V, a.voltage_V is None,
                             now)

    def step(self, t_s: float, demand_N: float) -> None:
        """The period at t_k = ``t_s``: the law's demand for t_k, the controller's answers to
        the samples of t_k, the plant's step to t_k+1 and its samples there."""
        self._answer(demand_N)
        sample = self.plant.step(self.plant.t_s)
        self.voltage_V = sample.voltage_applied_V
        self._publish()

    def finish(self, t_s: float, demand_N: float) -> None:
        """The run's last period (the car at rest): its samples were published, so they are
        answered as a lockstep run answers them; the plant steps no more."""
        self._answer(demand_N)

    # -- what the run leaves ----------------------------------------------------------------------
    def onsets(self) -> dict[str, float]:
        """First ERROR time of every condition, keyed ``plant:<key>`` / ``controller:<key>``."""
        out = {f'plant:{k}': v for k, v in self.plant_log.onsets.items()}
        out.update({f'controller:{k}': v for k, v in self.controller_log.onsets.items()})
        return out

    def counts(self) -> dict[str, dict[str, int]]:
        return {'plant': dict(self.plant.counts), 'controller': dict(self.controller.counts)}
