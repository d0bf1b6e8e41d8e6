"""Build any of the suite's control laws by name (used by ``ewb-sim`` and the controller node)."""

from __future__ import annotations

import dataclasses

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import Controller
from ewb_controller.full_smc import FullModelSMC, FullSMCConfig
from ewb_controller.pi_baseline import PIConfig, PIStateFeedback
from ewb_plant.params import EWBParams

__all__ = ['CONTROLLERS', 'make_controller']

#: Law names: adaptive SMC (default, eq 45/50/69), fixed SMC (eq 44), full-model SMC (eq 22),
#: PI state-feedback baseline (Fox et al. 2007).
CONTROLLERS = ('asmc', 'smc', 'full-smc', 'pi')


def make_controller(name: str, params: EWBParams, *, period_s: float = 1e-3,
                    estimator: str = 'taylor', reference: str = 'modified',
                    smc: SMCConfig | None = None, full_smc: FullSMCConfig | None = None,
                    pi: PIConfig | None = None) -> Controller:
    """A fresh law for a control period of ``period_s``. ``estimator`` and ``reference`` apply
    to asmc and smc only."""
    if name in ('asmc', 'smc'):
        base = SMCConfig() if smc is None else smc
        cfg = dataclasses.replace(base, adaptive=name == 'asmc', estimator=estimator,
                                  reference=reference)
        return ReducedSMC(params, cfg, period_s)
    if name == 'full-smc':
        return FullModelSMC(params, full_smc, period_s)
    if name == 'pi':
        return PIStateFeedback(params, pi, period_s)
    raise ValueError(f'controller={name!r}: expected one of {", ".join(CONTROLLERS)}')
