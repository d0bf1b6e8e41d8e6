"""The corner loop of the supervision tests: the paper's plant behind its motor driver.

The loop is the plant node's, in simulated time and without ROS: each period the command that
arrived (if any, and only if plausible - the node refuses the others before the driver sees
them), then the driver's step on the encoder reading, then the plant's step under the voltage
the driver chose.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Mapping, Sequence

from ewb_plant.driver import DriverConfig, DriverStep, MotorDriver
from ewb_plant.params import EWBParams
from ewb_plant.simulator import EWBSimulator

#: The suite's control period (1 kHz), ns; period k starts at ``k * DT_NS * 1e-9`` s exactly as
#: the lockstep plant node converts its integer stamps.
DT_NS = 1_000_000
DT_S = DT_NS * 1e-9


@dataclasses.dataclass(frozen=True)
class Period:
    """What happened in one control period of the corner loop (SI units)."""

    k: int
    t_s: float
    sent_V: float | None        #: what the controller sent this period (None: nothing)
    accepted: bool              #: plausible, so it reached ``MotorDriver.command``
    theta_rad: float            #: the encoder reading the driver stepped on
    omega_rad_s: float
    out: DriverStep             #: the driver's decision for this period
    clamp_force_N: float        #: the plant's clamp force at the end of the period


#: A controller's answer to the encoder sample (motor angle rad, rate rad/s) of a period.
Controller = Callable[[float, float], 'float | None']


def run_corner(params: EWBParams, sent: Sequence[float | None] | Controller, pad_mu: float,
               screw_efficiency: float, config: DriverConfig | None = None,
               actions: Mapping[int, Callable[[MotorDriver], object]] | None = None,
               periods: int | None = None) -> tuple[MotorDriver, list[Period]]:
    """Run the corner from rest.

    ``sent`` is what the controller sends in each period (``len(sent)`` periods), or a
    controller answering each period's encoder sample (then ``periods`` long). ``actions[k]``
    acts on the driver at the start of period k, before the command (as a service call would,
    between periods).
    """
    driver = MotorDriver(params, config)
    sim = EWBSimulator(params, pad_mu, screw_efficiency)
    n = len(sent) if periods is None and not callable(sent) else periods
    assert n is not None, 'a controller needs a number of periods'
    run = []
    for k in range(n):
        t = k * DT_NS * 1e-9
        if actions and k in actions:
            actions[k](driver)
        theta, omega = sim.measurement()
        u = sent(theta, omega) if callable(sent) else sent[k]
        accepted = u is not None and driver.plausible(u)
        if accepted:
            assert u is not None
            driver.command(u, t)
        out = driver.step(t, theta, omega)
        sim.step(out.voltage_V, DT_S)
        run.append(Period(k, t, u, accepted, theta, omega, out, sim.clamp_force_N))
    return driver, run
