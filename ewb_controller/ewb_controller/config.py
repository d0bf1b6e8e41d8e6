"""The controller node's configuration (plain Python): what a scenario sets for a controller.

The node declares its parameters from these fields (:mod:`ewb_runtime.parameters`); the offline
runner and the launcher build the same dataclasses, so a scenario is written once.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ewb_runtime.config import param

__all__ = ['ControllerConfig', 'DemandConfig', 'check_burst']

#: How many demand samples a lockstep reader keeps (the controller's, the recorder's).
LOCKSTEP_DEMAND_DEPTH = 5000


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    params_file: str = dataclasses.field(default='', metadata=param(
        'EWB parameter YAML (design values mu_c, eta_c, U_max, max clamp force); empty for '
        'the shipped nominal set.'))
    controller: str = dataclasses.field(default='asmc', metadata=param(
        'Control law: asmc, smc, pi, or a plug-in (package.module:Class, or a name registered '
        'under the entry-point group ewb.controllers). full-smc needs the full state at '
        '~50 kHz and runs offline only (ewb-sim).'))
    encoder_timeout_s: float = dataclasses.field(default=0.05, metadata=param(
        'Encoder silence (since the last valid sample) longer than this is an ERROR, s.',
        range=(0.001, 60.0), runtime=True))
    encoder_source: str = dataclasses.field(default='ewb_plant', metadata=param(
        'Node whose encoder (and force) samples are used (relative: in this namespace); empty '
        'binds the first writer.'))
    demand_source: str = dataclasses.field(default='ewb_demand', metadata=param(
        'Node whose demands are used (relative: in this namespace); empty binds the first '
        'writer.'))
    supply_measurement: bool = dataclasses.field(default=False, metadata=param(
        'Saturate at the supply voltage the plant measures (ewb/supply_voltage) instead of '
        'U_max; for a plant with a supply model.'))
    faults: str = dataclasses.field(default='', metadata=param(
        'Fault schedule, faults separated by ";" (the controller acts on its own: '
        'lie:controller:V).'))


@dataclasses.dataclass(frozen=True)
class DemandConfig:
    profile: str = dataclasses.field(default='step:30000', metadata=param(
        'step:F[,T_S] | modified:F[,RISE_S] | sine:MEAN,AMP,HZ | abs:... | csv:PATH (columns '
        't,clamp_force_N); changeable at runtime.', runtime=True, number_or_string=True))
    lookahead_s: float = dataclasses.field(default=0.02, metadata=param(
        'Lockstep: how far ahead of /clock samples are published, s.', range=(0.0, 10.0)))
    max_catch_up_s: float = dataclasses.field(default=1.0, metadata=param(
        'Lockstep: a /clock jump ahead of more than this is skipped, not played, s.',
        range=(0.0, 3600.0)))
    clock_reliable: bool = dataclasses.field(default=False, metadata=param(
        'Lockstep: read /clock reliably and in full (every sample in order) instead of the '
        "standard clock QoS (best effort, the newest only): a launcher's runs are exact then "
        'even across a /clock jump; a best-effort clock source (a bag player) is not matched.'))
    faults: str = dataclasses.field(default='', metadata=param(
        'Fault schedule, faults separated by ";" (the player acts on its own: drop, loss, '
        'stale-stamp, bad-stamp of the demand, bad-demand).'))
    fault_seed: int = dataclasses.field(default=0, metadata=param(
        "Seed of the schedule's random losses.", range=(0, 2**31 - 1)))


def check_burst(pace: Any, cfg: DemandConfig) -> None:
    """What one wake-up of a lockstep player may publish at once must fit its readers'
    histories: more would drop the oldest unread samples and the run would no longer be the
    offline run. ``pace``: the player's PacerConfig (mode, rate)."""
    burst = int((cfg.lookahead_s + cfg.max_catch_up_s) * pace.rate_hz) + 1
    if pace.mode == 'lockstep' and burst > LOCKSTEP_DEMAND_DEPTH:
        raise ValueError(f'lookahead_s={cfg.lookahead_s!r}: with max_catch_up_s='
                         f'{cfg.max_catch_up_s!r} at rate_hz={pace.rate_hz!r} up to {burst} '
                         'samples at once, more than a lockstep reader keeps '
                         f'({LOCKSTEP_DEMAND_DEPTH})')
