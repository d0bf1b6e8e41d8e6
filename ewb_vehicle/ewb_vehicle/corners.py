"""The four brake corners in the vehicle loop, behind one protocol.

:class:`EwbCorner` is one EWB actuator (the paper's full plant, exact under ZOH) with the motor
driver's supervision and one of the suite's laws, stepped exactly as the offline runner steps
them: the encoder sample at t_k goes to the law with the demand, the law's voltage through the
driver, and the driver's voltage over [t_k, t_k + period) into the plant.
:class:`IdealCorner` is the ideal actuator: its clamp force is the demand, one period later.
The vehicle's EWB corner of ``ewb-sim vehicle`` is the supervised one the ROS nodes run
(:class:`ewb_vehicle.supervised.SupervisedCorner`, plant and controller cores in lockstep);
:class:`EwbCorner` stays as the bare reference it reproduces bit for bit without faults.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

from ewb_controller.asmc import SMCConfig
from ewb_controller.base import Controller, Measurement, NEEDS_CLAMP_FORCE
from ewb_controller.factory import make_controller
from ewb_controller.pi_baseline import PIConfig
from ewb_plant.driver import DriverConfig, MotorDriver
from ewb_plant.params import EWBParams
from ewb_plant.simulator import EWBSimulator

__all__ = ['Corner', 'EwbCorner', 'IdealCorner', 'CornerLaw', 'ABS_SMC']


class Corner(Protocol):
    clamp_force_N: float      # ground truth at the current time t_k
    brake_force_N: float      # mu_p * F_N at t_k
    voltage_V: float          # the motor's voltage over the last step (NaN: no motor)

    def step(self, t_s: float, demand_N: float) -> None:
        """One control period: the controller answers the encoder sample at t_k = t_s with
        this demand, the plant advances to t_k + period."""
        ...


#: The SMC settings that follow ABS modulation best (docs/vehicle.md, "The EWB in the loop"):
#: the demand as a step (the modified reference re-plans a 0.2 s quintic at every change) and
#: the time-optimal sliding law (the 12 V braking-curve surface; the paper's linear surface is a
#: 49 ms first-order lag).
ABS_SMC = SMCConfig(reference='step', sliding_law='time-optimal')


@dataclasses.dataclass(frozen=True)
class CornerLaw:
    """Which of the suite's laws runs a corner, and its options.

    Parameters
    ----------
    controller : str
        ``asmc``, ``smc`` or ``pi`` (``ewb_controller.factory``).
    reference : str
        ``step`` or ``modified`` (asmc/smc).
    sliding_law : str
        ``paper`` or ``time-optimal`` (asmc/smc).
    smc : SMCConfig or None
        Further SMC gains; ``reference`` and ``sliding_law`` above take precedence.
    pi : PIConfig or None
        The PI baseline's gains.
    """

    controller: str = 'asmc'
    reference: str = ABS_SMC.reference
    sliding_law: str = ABS_SMC.sliding_law
    smc: SMCConfig | None = None
    pi: PIConfig | None = None

    def make(self, params: EWBParams, period_s: float) -> Controller:
        base = SMCConfig() if self.smc is None else self.smc
        smc = dataclasses.replace(base, reference=self.reference,
                                  sliding_law=self.sliding_law)
        return make_controller(self.controller, params, period_s=period_s,
                               reference=self.reference, smc=smc, pi=self.pi)


class EwbCorner:
    """One EWB corner: plant, motor driver and law (module docstring).

    Parameters
    ----------
    params : EWBParams
        The actuator; the law is designed on it (mu_c, eta_c of the file).
    pad_mu : float
        This corner's true pad friction mu_p.
    screw_efficiency : float
        This corner's true eta_p.
    law : CornerLaw
        The controller and its options.
    period_s : float
        The control period.
    driver : DriverConfig or None
        The driver's supervision settings.
    """

    def __init__(self, params: EWBParams, pad_mu: float, screw_efficiency: float,
                 law: CornerLaw | None = None, period_s: float = 1e-3,
                 driver: DriverConfig | None = None) -> None:
        self.law_config = CornerLaw() if law is None else law
        self.period_s = float(period_s)
        self.pad_mu = float(pad_mu)
        self.plant = EWBSimulator(params, pad_mu, screw_efficiency)
        self.driver = MotorDriver(params, driver)
        self.law = self.law_config.make(params, self.period_s)
        self._needs_force = NEEDS_CLAMP_FORCE in self.law.needs
        self.voltage_V = math.nan
        self._sample()

    def _sample(self) -> None:
        self.clamp_force_N = self.plant.clamp_force_N
        self.brake_force_N = self.pad_mu * self.clamp_force_N

    def step(self, t_s: float, demand_N: float) -> None:
        plant = self.plant
        theta, omega = plant.measurement()
        meas = Measurement(
            motor_angle_rad=theta, motor_rate_rad_s=omega,
            clamp_force_N=plant.clamp_force_N if self._needs_force else math.nan,
            supply_voltage_V=plant.supply_voltage_V if plant.has_supply_model else math.nan)
        out = self.law.update(t_s, meas, demand_N)
        self.driver.command(out.voltage_V, t_s)
        applied = self.driver.step(t_s, theta, omega)
        plant.step(applied.voltage_V, self.period_s)
        self.voltage_V = applied.voltage_V
        self._sample()


class IdealCorner:
    """The ideal actuator: the clamp force at t_k + period is the demand given at t_k."""

    def __init__(self, pad_mu: float = 0.35) -> None:
        self.pad_mu = float(pad_mu)
        self.clamp_force_N = 0.0
        self.brake_force_N = 0.0
        self.voltage_V = math.nan

    def step(self, t_s: float, demand_N: float) -> None:
        self.clamp_force_N = float(demand_N)
        self.brake_force_N = self.pad_mu * self.clamp_force_N
