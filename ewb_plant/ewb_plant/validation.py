"""Whether a plant's settings make a run this model can simulate (plain Python)."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ewb_plant.config import PlantConfig
from ewb_plant.driver import DriverConfig
from ewb_plant.friction import parse_mu_profile
from ewb_plant.params import EWBParams, ParameterError, check_pad_mu
from ewb_runtime.config import config_from_values
from ewb_runtime.faults import parse_faults

__all__ = ['check_plant_values']

#: mu_p(t) is checked over the run, or this long when the run has no end, s.
HORIZON_S = 10.0


def check_plant_values(params: EWBParams, v: Mapping[str, Any]) -> None:
    """Raise ValueError naming the first setting the plant cannot run with."""
    config_from_values(PlantConfig, v)
    config_from_values(DriverConfig, v)
    try:
        profile = parse_mu_profile(v['pad_mu'])
    except (ValueError, OSError) as exc:
        raise ValueError(f'pad_mu={v["pad_mu"]!r}: {exc}') from None
    horizon = max(float(v['duration_s']), HORIZON_S)
    for t in np.linspace(0.0, horizon, 401):
        try:
            check_pad_mu(params, profile(float(t)), 'pad_mu')
        except ParameterError as exc:
            raise ValueError(f'pad_mu={v["pad_mu"]!r} at t={t:.3g} s: {exc.reason}') from None
    eta = v['screw_efficiency']
    if not (isinstance(eta, float) and math.isfinite(eta) and 0.0 < eta <= 1.0):
        raise ValueError(f'screw_efficiency={eta!r}: must lie in (0, 1]')
    parse_faults(v['faults'])
