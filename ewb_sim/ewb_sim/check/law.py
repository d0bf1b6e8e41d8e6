"""The law ``ewb-check`` scores: its value, the scenarios it runs and the commands that rerun them.

A law is a built-in name (``asmc``, ``smc``, ``pi``, ...), a plug-in (``package.module:Class``
or an entry point of ``ewb.controllers``), or ``external[:NODE_FQN]``: a controller node the
user starts, scored through ``ewb-bringup`` (:mod:`ewb_sim.check.external`).
"""

from __future__ import annotations

import dataclasses
import importlib
import shlex
import sys
import sysconfig
from pathlib import Path
from typing import Any

from ewb_controller.asmc import SLIDING_LAWS
from ewb_controller.factory import BUILTIN_CONTROLLERS, ControllerError, check_controller
from ewb_sim.spec import RunSpec, SpecError, validate
from ewb_sim.sweep import command_for_spec

__all__ = ['Law', 'REFERENCE_LAW', 'EXTERNAL']

#: The value that names a controller node the user runs.
EXTERNAL = 'external'


@dataclasses.dataclass(frozen=True)
class Law:
    """A law under test.

    Parameters
    ----------
    controller : str
        The ``--controller`` value (for an external law: ``external[:NODE_FQN]``).
    reference : str
        The built-in SMC's reference shaping; ``step``: every battery demand is a step or a
        profile the law is scored on as it comes (the modified reference is a 0.2 s step shaper
        that would be scored in its place). A plug-in ignores it.
    sliding_law : str
        The built-in SMC's sliding law.
    """

    controller: str
    reference: str = 'step'
    sliding_law: str = 'paper'

    @property
    def external(self) -> bool:
        return self.controller == EXTERNAL or self.controller.startswith(EXTERNAL + ':')

    @property
    def node(self) -> str:
        """The external node's fully qualified name ('' when not named)."""
        return self.controller.partition(':')[2] if self.external else ''

    @property
    def label(self) -> str:
        """How the report names the law."""
        extra = [f'{self.reference} reference'] if self.reference != 'step' else []
        if self.sliding_law != 'paper':
            extra.append(f'{self.sliding_law} sliding law')
        return self.controller + (f' ({", ".join(extra)})' if extra else '')

    def check(self) -> None:
        """Raise :class:`SpecError` naming the option if the law cannot be scored."""
        if self.reference not in ('step', 'modified'):
            raise SpecError(f'--reference={self.reference!r}: expected step or modified')
        if self.sliding_law not in SLIDING_LAWS:
            raise SpecError(f'--sliding-law={self.sliding_law!r}: expected one of '
                            f'{", ".join(SLIDING_LAWS)}')
        if self.external:
            return
        try:
            check_controller(self.controller)
        except ControllerError as exc:
            raise SpecError(f'--controller {exc}') from None

    def spec(self, **fields: Any) -> RunSpec:
        """A validated scenario of this law (``fields``: RunSpec fields beyond the law's)."""
        controller = 'asmc' if self.external else self.controller
        return validate(RunSpec(controller=controller, reference=self.reference,
                                sliding_law=self.sliding_law, **fields))

    # -- rerun commands ---------------------------------------------------------------------------
    def command(self, spec: RunSpec, out: str) -> str:
        """The command that reruns ``spec`` with this law, ready to paste."""
        if self.external:
            from ewb_sim.check.external import bringup_command
            return bringup_command(self, spec, out)
        return self.prefix() + command_for_spec(spec, out)

    def prefix(self) -> str:
        """``PYTHONPATH=DIR `` where the plug-in's module is found outside the installed
        packages (a directory the user put on the path), else ''."""
        if self.external or self.controller in BUILTIN_CONTROLLERS or ':' not in self.controller:
            return ''
        module_name = self.controller.partition(':')[0].strip()
        try:
            module = importlib.import_module(module_name)
        except Exception:          # check() has named it already; no prefix to offer
            return ''
        file = getattr(module, '__file__', None)
        if not file:
            return ''
        path = Path(file).resolve()
        depth = module_name.count('.') + (1 if path.name == '__init__.py' else 0)
        root = path.parents[depth]
        installed = {Path(p).resolve() for p in (sysconfig.get_paths()['purelib'],
                                                 sysconfig.get_paths()['platlib'])}
        if root in installed or str(root) == str(Path(sys.prefix).resolve()):
            return ''
        return f'PYTHONPATH={shlex.quote(str(root))} '


#: The suite's own law, as the check scores it: the figures every criterion is compared with.
REFERENCE_LAW = Law('asmc')
