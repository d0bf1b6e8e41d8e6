"""The plant node's configuration (plain Python): what a scenario sets for a corner's plant.

The node declares its parameters from these fields (:mod:`ewb_runtime.parameters`); the offline
runner and the launcher build the same dataclasses, so a scenario is written once.
"""

from __future__ import annotations

import dataclasses

from ewb_runtime.config import param

__all__ = ['PlantConfig', 'CLOCK_TARGETS']

#: Where a lockstep plant publishes its simulated time.
CLOCK_TARGETS = ('global', 'corner', 'none')


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    params_file: str = dataclasses.field(default='', metadata=param(
        'EWB parameter YAML; empty for the shipped nominal set.'))
    pad_mu: str = dataclasses.field(default='0.35', metadata=param(
        'Plant pad friction mu_p: a number, sine:MEAN,AMP,HZ, step:BEFORE,AFTER,T_S or '
        'csv:PATH. Changeable at runtime.', runtime=True, number_or_string=True))
    screw_efficiency: float = dataclasses.field(default=0.65, metadata=param(
        'Plant screw efficiency eta_p. Changeable at runtime.', range=(0.01, 1.0),
        runtime=True))
    duration_s: float = dataclasses.field(default=0.0, metadata=param(
        'Stop after this much simulated time and exit (see linger); 0 runs on.',
        range=(0.0, 1.0e6)))
    linger: bool = dataclasses.field(default=False, metadata=param(
        'Once the run has ended, stay up (serving late readers) until stopped, instead of '
        'exiting.'))
    clock: str = dataclasses.field(default='global', metadata=param(
        'Lockstep: publish simulated time on /clock (global: one corner), on ewb/clock '
        '(corner: several corners, a clock authority publishes /clock), or not at all.',
        choices=CLOCK_TARGETS))
    clock_period_s: float = dataclasses.field(default=0.005, metadata=param(
        'Lockstep: simulated time is published every this much of it, s.', range=(0.0, 1.0)))
    autostart: bool = dataclasses.field(default=True, metadata=param(
        'Start once a controller is connected; otherwise wait for the ~/start service.'))
    command_source: str = dataclasses.field(default='ewb_controller', metadata=param(
        "Node whose commands are obeyed (a relative name resolves in this node's "
        'namespace); empty binds the first writer.'))
    faults: str = dataclasses.field(default='', metadata=param(
        'Fault schedule, faults separated by ";" (the plant acts on its own: nan-encoder, '
        'drop/loss/stale-stamp/bad-stamp of the encoder, drop/loss of commands, clock-jump).'))
    fault_seed: int = dataclasses.field(default=0, metadata=param(
        "Seed of the schedule's random losses.", range=(0, 2**31 - 1)))
