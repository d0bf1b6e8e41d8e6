"""Build any control law by name: the suite's own, or a plug-in (used by every ``ewb-sim`` tool
through ``RunSpec.make_controller``, and by the controller node).

A controller value (``--controller``) is one of

* a built-in name: ``asmc``, ``smc``, ``full-smc``, ``pi`` (:data:`BUILTIN_CONTROLLERS`);
* ``package.module:Class``: a class importable from ``sys.path`` (e.g. a directory on
  PYTHONPATH);
* a name registered under the entry-point group ``ewb.controllers`` (:data:`ENTRY_POINT_GROUP`)
  by an installed distribution (``name = package.module:Class``); a built-in name wins.

A plug-in class is constructed as ``Class(params, period_s)`` (the run's
:class:`~ewb_plant.params.EWBParams` and the control period in s, positionally) and follows
:class:`ewb_controller.base.Controller`: ``update(t_s, measurement, demand_N) -> ControlOutput``,
``reset()``, ``needs`` (a frozenset of ``ewb_controller.base.NEEDS_*``), ``name``. Optional:

* ``hold_voltage(measurement)``: without it the suite holds with the design model's equilibrium
  voltage ``q(mu_c) theta / r`` (eq 39 at rest, the run's mu_c and eta_c), saturated at the
  supply limit, and leaves the law's own state as it is;
* ``reconfigure(config)`` (and ``config``): without them the law's settings are fixed for the
  run - ``reconfigure`` gives the same law back and ``config`` is None.

A class with ``array_native = True`` is also constructed as ``Class([params_1, ..., params_N],
period_s)`` and stepped with arrays of shape (N,) (:mod:`ewb_controller.base`): ``ewb-sim
sweep`` runs it batched; any other plug-in runs there one instance per scenario.

Every problem with a value is a :class:`ControllerError`, one line naming the value and what is
wrong (an unknown name, a module that does not import, a missing class, a class of the wrong
shape); the command-line tools turn it into exit code 2.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
from importlib.metadata import entry_points
from typing import Any, Sequence

from ewb_controller.asmc import ReducedSMC, SMCConfig
from ewb_controller.base import (NEEDS, ArrayController, Controller, Measurement,
                                 is_array_native, saturate, supply_limit)
from ewb_controller.full_smc import FullModelSMC, FullSMCConfig
from ewb_controller.pi_baseline import PIConfig, PIStateFeedback
from ewb_plant.model import reduced_coefficients
from ewb_plant.params import EWBParams, load_params

__all__ = ['CONTROLLERS', 'BUILTIN_CONTROLLERS', 'ENTRY_POINT_GROUP', 'ControllerError',
           'controller_names', 'check_controller', 'controller_is_array_native',
           'make_controller', 'make_array_controller']

#: Built-in law names: adaptive SMC (default, eq 45/50/69), fixed SMC (eq 44), full-model SMC
#: (eq 22), PI state-feedback baseline (Fox et al. 2007).
BUILTIN_CONTROLLERS = ('asmc', 'smc', 'full-smc', 'pi')
#: The built-in names (what a list of choices used to hold; see :func:`controller_names`).
CONTROLLERS = BUILTIN_CONTROLLERS
#: Entry-point group under which distributions register plug-in laws.
ENTRY_POINT_GROUP = 'ewb.controllers'
#: The built-in laws that are array-native (``ReducedSMC``).
_ARRAY_BUILTINS = ('asmc', 'smc')
_PROTOCOL = 'update(t_s, measurement, demand_N), reset(), needs, name'


class ControllerError(ValueError):
    """A controller value that names no usable law. ``str()`` is one line:
    ``'<value>': <what is wrong>``."""

    def __init__(self, spec: str, reason: str) -> None:
        self.spec = spec
        self.reason = ' '.join(reason.split())
        super().__init__(f'{spec!r}: {self.reason}')


def controller_names() -> tuple[str, ...]:
    """The names a controller value may take besides ``package.module:Class``: the built-ins,
    then the entry points' (sorted)."""
    registered = {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return BUILTIN_CONTROLLERS + tuple(sorted(registered - set(BUILTIN_CONTROLLERS)))


def _unknown(spec: str) -> ControllerError:
    return ControllerError(spec, f'unknown controller: expected one of '
                           f'{", ".join(controller_names())}, or package.module:Class')


@functools.lru_cache(maxsize=None)
def _plugin_class(spec: str) -> type[Any]:
    """The class a plug-in value names, its shape checked (ControllerError otherwise)."""
    if ':' in spec:
        module_name, _, attr = spec.partition(':')
        origin = ''
    else:
        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == spec]
        if not found:
            raise _unknown(spec)
        module_name, attr = found[0].module, found[0].attr
        origin = f'entry point {ENTRY_POINT_GROUP}:{spec} = {found[0].value}: '
    if not module_name.strip() or not attr.strip():
        raise ControllerError(spec, f'{origin}expected package.module:Class')
    try:
        obj: Any = importlib.import_module(module_name.strip())
    except Exception as exc:       # whatever the user's module raises while it imports
        raise ControllerError(spec, f'{origin}module {module_name!r} does not import: '
                              f'{type(exc).__name__}: {exc}') from None
    for part in attr.strip().split('.'):
        if not hasattr(obj, part):
            raise ControllerError(spec, f'{origin}module {module_name!r} has no class {attr!r}')
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        raise ControllerError(spec, f'{origin}{attr} is a {type(obj).__name__}, not a class')
    for method in ('update', 'reset'):
        if not callable(getattr(obj, method, None)):
            raise ControllerError(spec, f'{origin}class {attr} has no {method}() (a law has '
                                  f'{_PROTOCOL})')
    for what, call, args in (('the constructor', obj, (None, 1e-3)),
                             ('update', getattr(obj, 'update'), (None, 0.0, None, 0.0))):
        try:
            signature = inspect.signature(call)
        except (TypeError, ValueError):
            continue               # nothing to read (a C type): the construction will tell
        try:
            signature.bind(*args)
        except TypeError:
            wanted = ('(params, period_s)' if what == 'the constructor'
                      else '(self, t_s, measurement, demand_N)')
            raise ControllerError(spec, f'{origin}class {attr}: {what} takes {signature}, '
                                  f'not {wanted}') from None
    return obj


def _construct(spec: str, cls: type[Any], params: Any, period_s: float) -> Any:
    try:
        law = cls(params, period_s)
    except Exception as exc:       # the plug-in's own refusal, named with the value
        raise ControllerError(spec, f'{cls.__name__}(params, period_s) raised '
                              f'{type(exc).__name__}: {exc}') from exc
    name = getattr(law, 'name', None)
    if not isinstance(name, str) or not name:
        raise ControllerError(spec, f'{cls.__name__}.name={name!r}: must be a non-empty string')
    needs = getattr(law, 'needs', None)
    if not isinstance(needs, frozenset) or not needs <= NEEDS:
        raise ControllerError(spec, f'{cls.__name__}.needs={needs!r}: must be a frozenset of '
                              f'ewb_controller.base.NEEDS_* ({", ".join(sorted(NEEDS))})')
    return law


@functools.lru_cache(maxsize=None)
def _checked(spec: str) -> None:
    # One trial construction on the nominal parameters: name and needs are instance attributes
    # as often as class ones.
    if spec not in BUILTIN_CONTROLLERS:
        _construct(spec, _plugin_class(spec), load_params(None), 1e-3)


def check_controller(spec: str) -> None:
    """Raise :class:`ControllerError` if ``spec`` names no usable law (a plug-in is imported and
    built once on the nominal parameters; the verdict is kept for the process)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ControllerError(str(spec), 'expected a law name or package.module:Class')
    _checked(spec)


def controller_is_array_native(spec: str) -> bool:
    """Whether the law ``spec`` names steps N scenarios at once (``ewb-sim sweep`` batches it)."""
    if spec in BUILTIN_CONTROLLERS:
        return spec in _ARRAY_BUILTINS
    return is_array_native(_plugin_class(spec))


class _PluginLaw:
    """A plug-in law with the suite's fallbacks for the optional members it leaves out (module
    docstring); everything else is the law's own."""

    def __init__(self, law: Any, params: EWBParams) -> None:
        self.law = law
        self.name: str = law.name
        self.needs: frozenset[str] = law.needs
        self.config: Any = getattr(law, 'config', None)
        self._params = params
        c = reduced_coefficients(params, params.pad_mu_nominal)
        self._hold_per_rad = c.q / c.r
        self._u_max = params.supply_voltage_max_V

    def reset(self) -> None:
        self.law.reset()

    def update(self, t_s: float, measurement: Measurement, demand_N: float) -> Any:
        return self.law.update(t_s, measurement, demand_N)

    def hold_voltage(self, measurement: Measurement) -> float:
        if hasattr(self.law, 'hold_voltage'):
            return float(self.law.hold_voltage(measurement))
        return saturate(self._hold_per_rad * measurement.motor_angle_rad,
                        supply_limit(measurement, self._u_max))

    def reconfigure(self, config: Any) -> Any:
        if hasattr(self.law, 'reconfigure'):
            return _complete(self.law.reconfigure(config), self._params)
        return self

    def __getattr__(self, attr: str) -> Any:
        if attr == 'law':          # not set yet: no delegation to itself
            raise AttributeError(attr)
        return getattr(self.law, attr)


def _complete(law: Any, params: EWBParams) -> Controller:
    """The law itself if it has every member of the protocol, else it with the fallbacks."""
    if all(hasattr(law, a) for a in ('hold_voltage', 'reconfigure', 'config')):
        return law  # type: ignore[no-any-return]
    return _PluginLaw(law, params)


def make_controller(name: str, params: EWBParams, *, period_s: float = 1e-3,
                    estimator: str = 'taylor', reference: str = 'modified',
                    smc: SMCConfig | None = None, full_smc: FullSMCConfig | None = None,
                    pi: PIConfig | None = None) -> Controller:
    """A fresh law for one run at a control period of ``period_s``. ``estimator``,
    ``reference`` and ``smc`` apply to asmc and smc only; a plug-in is ``Class(params,
    period_s)``. Raises :class:`ControllerError` for a value that names no usable law."""
    if name in ('asmc', 'smc'):
        base = SMCConfig() if smc is None else smc
        cfg = dataclasses.replace(base, adaptive=name == 'asmc', estimator=estimator,
                                  reference=reference)
        return ReducedSMC(params, cfg, period_s)
    if name == 'full-smc':
        return FullModelSMC(params, full_smc, period_s)
    if name == 'pi':
        return PIStateFeedback(params, pi, period_s)
    if not isinstance(name, str) or not name.strip():
        raise ControllerError(str(name), 'expected a law name or package.module:Class')
    return _complete(_construct(name, _plugin_class(name), params, period_s), params)


def make_array_controller(name: str, params: Sequence[EWBParams], *, period_s: float = 1e-3,
                          estimator: str = 'taylor', reference: str = 'modified',
                          smc: SMCConfig | None = None) -> ArrayController:
    """One law for N scenarios (``params`` one set per scenario), for an array-native law;
    :class:`ControllerError` for any other."""
    designs = list(params)
    if name in _ARRAY_BUILTINS:
        base = SMCConfig() if smc is None else smc
        cfg = dataclasses.replace(base, adaptive=name == 'asmc', estimator=estimator,
                                  reference=reference)
        return ReducedSMC(designs, cfg, period_s)
    if not controller_is_array_native(name):
        raise ControllerError(name, 'not array-native (a law for N scenarios at once declares '
                              'array_native = True)')
    law: ArrayController = _construct(name, _plugin_class(name), designs, period_s)
    return law
