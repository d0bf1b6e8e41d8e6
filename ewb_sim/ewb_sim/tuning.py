"""Tuning by simulation: choices the paper makes by running the closed loop.

Section 6 compares the PI baseline with the adaptive SMC "consuming the same input energy";
:func:`energy_matched_bandwidth` finds that PI bandwidth by bisection on closed-loop runs. The
law itself (:class:`ewb_controller.pi_baseline.PIStateFeedback`) only takes the result.
"""

from __future__ import annotations

import functools
import math

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import Controller
from ewb_controller.pi_baseline import PIConfig, PIStateFeedback
from ewb_plant.params import EWBParams
from ewb_plant.simulator import EWBSimulator
from ewb_sim.metrics import compute_metrics
from ewb_sim.runner import CONTROL_RATE_HZ, Scenario, constant_demand, simulate

__all__ = ['energy_matched_bandwidth']


@functools.lru_cache(maxsize=16)
def energy_matched_bandwidth(params: EWBParams, pair_damping: float = 0.7,
                             pair_ratio: float = 1.0, demand_N: float = 30000.0,
                             duration_s: float = 1.0, rate_hz: float = CONTROL_RATE_HZ) -> float:
    """Bandwidth (rad/s) at which the baseline's input energy at mu_p = mu_c, step reference,
    equals the adaptive SMC's (section 6: "consume the same input energy")."""
    scenario = Scenario(duration_s, rate_hz)
    mu = params.pad_mu_nominal
    period = 1.0 / rate_hz

    def energy(ctrl: Controller) -> float:
        trace = simulate(EWBSimulator(params, mu), ctrl, constant_demand(demand_N), scenario)
        return float(compute_metrics(trace)['input_energy_J'])

    target = energy(ReducedSMC(params, SMCConfig(reference='step'), period))
    lo, hi = 1.0, 400.0
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        e = energy(PIStateFeedback(params, PIConfig(mid, pair_damping, pair_ratio), period))
        if e < target:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-4:
            break
    return math.sqrt(lo * hi)
