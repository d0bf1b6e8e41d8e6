"""An external law: a controller node the user starts, scored through ``ewb-bringup``.

This needs ``ewb-bringup --controller external[:NODE_FQN]`` (everything but the controller; it
waits for a writer on ``ewb/motor_voltage`` that answers the encoder). Until the installed
``ewb-bringup`` offers it, ``ewb-check --controller external`` is refused (exit 2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ewb_sim.metrics import Trace
from ewb_sim.spec import SpecError

__all__ = ['check_external', 'run_external', 'bringup_command', 'ExternalRun']


@dataclasses.dataclass
class ExternalRun:
    trace: Trace
    non_finite_commands: int


def check_external(law: Any) -> None:
    """Raise :class:`SpecError` if an external law cannot be scored here."""
    raise SpecError(f'--controller={law.controller!r}: an external controller needs '
                    'ewb-bringup --controller external, which this installation does not have')


def run_external(law: Any, spec: Any, out: Path) -> ExternalRun:
    check_external(law)
    raise AssertionError('unreachable')


def bringup_command(law: Any, spec: Any, out: str) -> str:
    check_external(law)
    raise AssertionError('unreachable')
