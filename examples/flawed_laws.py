"""Deliberately flawed variants of the suite's adaptive SMC, to show what ``ewb-check`` finds.

Each is the built-in ``asmc`` as ``ewb-check`` scores it (the paper's sliding law, step
reference, Taylor estimator) with one flaw in how it treats its own inputs, and each should fail
exactly the criteria that flaw targets::

    PYTHONPATH=examples ewb-check --controller flawed_laws:HoldLatch --out out/latch

* :class:`HoldLatch` - latches a steady demand and lets go only on a rise or a full release: it
  ignores the stale-demand policy's ramp to the safe demand (the demand it tracks stopped
  arriving, the law keeps braking on it);
* :class:`GapIntegrator` - a force trim that integrates over the time since its last sample:
  across encoder silence it integrates the released brake's error over the whole gap and
  overshoots when the samples resume;
* :class:`FixedGain` - no adaptation: tuned at mu_c = 0.35 only (the built-in ``smc``), it
  misses the force at the paper's mu_p 0.2 and 0.6 and over the robustness sweep;
* :class:`PerUnitNaN` - computes its command per unit of the demand: at a zero demand (the end of
  the stale-demand ramp) 0/0 gives a NaN command, which the suite's controller core replaces
  with the holding voltage and counts.

All four are array-native (``ewb-sim sweep`` batches them): their state is per scenario, the
flaw written with masks.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import ControlOutput, Measurement

#: The configuration ``ewb-check`` gives the built-in asmc.
CHECKED = SMCConfig(reference='step')


def _zeros(law: ReducedSMC) -> Any:
    """A per-scenario state of zeros: a float for one run, an (N,) array for N scenarios."""
    return 0.0 if law.size is None else np.zeros(law.size)


class HoldLatch(ReducedSMC):
    """Latches a demand that held ``latch_after_s``; keeps it until the demand rises above it or
    falls to zero. Meant to stop the wedge hunting at a steady application, it also holds the
    brake on through the stale-demand policy's ramp (hold, then down to the safe demand)."""

    latch_after_s = 0.3
    #: A demand within this of the last one is unchanged, N.
    steady_N = 1.0

    def __init__(self, params: Any, period_s: float) -> None:
        super().__init__(params, CHECKED, period_s)
        self.name = 'asmc-hold-latch'

    def reset(self) -> None:
        super().reset()
        self._last: Any = _zeros(self)
        self._steady_since: Any = _zeros(self)
        self._latched: Any = _zeros(self) > 1.0
        self._held: Any = _zeros(self)

    def update(self, t_s: float, measurement: Measurement[Any],
               demand_N: Any) -> ControlOutput[Any, Any]:
        m = self._ops
        changed = abs(demand_N - self._last) > self.steady_N
        self._steady_since = m.where(changed, t_s, self._steady_since)
        self._last = m.keep(demand_N)
        let_go = self._latched & ((demand_N > self._held + self.steady_N)
                                  | (demand_N <= self.steady_N))
        latch = m.logical_not(self._latched) & m.logical_not(changed) & (
            t_s - self._steady_since >= self.latch_after_s) & (demand_N > self.steady_N)
        self._held = m.where(latch, demand_N, self._held)
        self._latched = (self._latched & m.logical_not(let_go)) | latch
        return super().update(t_s, measurement, m.where(self._latched, self._held, demand_N))


class GapIntegrator(ReducedSMC):
    """Adds ``gain * integral(demand - F_N-hat) dt`` to the demand, integrated while its last
    output was not saturated, with ``dt`` the time since its previous sample: a gap in the
    samples counts in full (the suite's laws count at most MAX_SKIPPED_PERIODS and hold their
    adaptation through encoder silence)."""

    gain_per_s = 0.5

    def __init__(self, params: Any, period_s: float) -> None:
        super().__init__(params, CHECKED, period_s)
        self.name = 'asmc-gap-integrator'

    def reset(self) -> None:
        super().reset()
        self._integral: Any = _zeros(self)
        self._t_last: float | None = None
        self._free: Any = _zeros(self) < 1.0

    def update(self, t_s: float, measurement: Measurement[Any],
               demand_N: Any) -> ControlOutput[Any, Any]:
        m = self._ops
        est = self.estimator
        force_hat = est.clamp_force_for_angle(est.k_drive_from_q(self.q_hat),
                                              measurement.motor_angle_rad)
        if self._t_last is not None:
            dt = t_s - self._t_last
            self._integral = m.where(self._free, self._integral + (demand_N - force_hat) * dt,
                                     self._integral)
        self._t_last = t_s
        out = super().update(t_s, measurement, demand_N + self.gain_per_s * self._integral)
        self._free = m.logical_not(out.saturated)
        return out


class FixedGain(ReducedSMC):
    """The SMC of eq 44 without adaptation: q at the design mu_c = 0.35 for ever (the built-in
    ``smc`` with ewb-check's configuration)."""

    def __init__(self, params: Any, period_s: float) -> None:
        super().__init__(params, dataclasses.replace(CHECKED, adaptive=False), period_s)
        self.name = 'smc-fixed-gain'


class PerUnitNaN(ReducedSMC):
    """Scales its command to per unit of the demand and back (``(u / F_d) * F_d``): the same
    voltage for any demand but zero, where it is 0/0."""

    def __init__(self, params: Any, period_s: float) -> None:
        super().__init__(params, CHECKED, period_s)
        self.name = 'asmc-per-unit'

    def update(self, t_s: float, measurement: Measurement[Any],
               demand_N: Any) -> ControlOutput[Any, Any]:
        out = super().update(t_s, measurement, demand_N)
        with np.errstate(invalid='ignore', divide='ignore'):
            per_unit = (np.asarray(out.voltage_V, dtype=float)
                        / np.asarray(demand_N, dtype=float))
            volts = per_unit * demand_N
        return dataclasses.replace(out, voltage_V=float(volts) if self.size is None else volts)
