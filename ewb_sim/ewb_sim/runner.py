"""Closed- and open-loop simulation of a scenario, plant and law stepped in lockstep."""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from ewb_controller.base import Controller, Measurement, NEEDS_CLAMP_FORCE, NEEDS_FULL_STATE
from ewb_sim.metrics import Trace
from ewb_plant.simulator import EWBSimulator
from ewb_runtime.config import PacerConfig, default_of

__all__ = ['Scenario', 'simulate', 'simulate_open_loop', 'constant_demand', 'DIVERGENCE_FACTOR']

#: A run is declared diverged once |F_N| exceeds this multiple of the largest demand.
DIVERGENCE_FACTOR = 3.0


def constant_demand(force_N: float) -> Callable[[float], float]:
    """A demand applied as a step at t = 0 (the paper's scenarios)."""
    return lambda t_s: force_N


#: The control rate, Hz: the nodes' (their pacer's) default, written there once.
CONTROL_RATE_HZ: float = default_of(PacerConfig, 'rate_hz')


@dataclasses.dataclass(frozen=True)
class Scenario:
    duration_s: float = 1.0
    rate_hz: float = CONTROL_RATE_HZ

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f'duration_s={self.duration_s!r}: must be > 0')
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f'rate_hz={self.rate_hz!r}: must be > 0')

    @property
    def steps(self) -> int:
        return int(round(self.duration_s * self.rate_hz))

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def simulate(plant: EWBSimulator, controller: Controller, demand: Callable[[float], float],
             scenario: Scenario, force_limit_N: float | None = None) -> Trace:
    """Run ``controller`` against ``plant`` for ``scenario``; stop early if it diverges.

    Time of step k is ``k * period`` exactly (not accumulated) so that a lockstep ROS run
    reproduces it bit for bit.
    """
    dt = scenario.period_s
    rows: list[tuple[float, ...]] = []
    energy: list[float] = []
    sliding: list[float] = []
    diverged = False
    peak_demand = 0.0
    for k in range(scenario.steps):
        t = k * dt
        d = float(demand(t))
        peak_demand = max(peak_demand, abs(d))
        x = plant.state
        force = plant.clamp_force_N
        # What the law reads: the encoder (exact, or as the actuator effects make it) and, with
        # a supply model, the measured supply it saturates at; the trace keeps the truth.
        theta_m, omega_m = plant.measurement()
        meas = Measurement(
            motor_angle_rad=theta_m, motor_rate_rad_s=omega_m,
            clamp_force_N=force if NEEDS_CLAMP_FORCE in controller.needs else math.nan,
            full_state=x.copy() if NEEDS_FULL_STATE in controller.needs else None,
            supply_voltage_V=plant.supply_voltage_V if plant.has_supply_model else math.nan)
        out = controller.update(t, meas, d)
        sample = plant.step(out.voltage_V, dt)
        rows.append((t, d, force, sample.voltage_applied_V, float(x[2]), float(x[3]),
                     float(x[4]), sample.pad_mu, out.pad_mu_hat))
        energy.append(sample.step_energy_J)
        sliding.append(out.sliding_variable)
        limit = force_limit_N if force_limit_N is not None else DIVERGENCE_FACTOR * peak_demand
        if not np.all(np.isfinite(plant.state)) or (
                limit > 0 and abs(plant.clamp_force_N) > limit):
            diverged = True
            break
    return Trace.from_rows(rows, energy, diverged, sliding)


def simulate_open_loop(plant: EWBSimulator, voltage: Callable[[float], float],
                       scenario: Scenario) -> Trace:
    """Drive the plant with a voltage profile and no controller."""
    dt = scenario.period_s
    rows: list[tuple[float, ...]] = []
    energy: list[float] = []
    for k in range(scenario.steps):
        t = k * dt
        x = plant.state
        force = plant.clamp_force_N
        sample = plant.step(float(voltage(t)), dt)
        rows.append((t, math.nan, force, sample.voltage_applied_V, float(x[2]), float(x[3]),
                     float(x[4]), sample.pad_mu, math.nan))
        energy.append(sample.step_energy_J)
    return Trace.from_rows(rows, energy, False)
