"""ROS parameters declared once, from a dataclass (one source of truth for every default).

A configuration is a frozen dataclass whose fields carry their description, range and whether
they may change at runtime as plain field metadata (``field(metadata={'doc': ..., 'range': ...,
'runtime': ...})``, or :func:`param` to spell it; plain dicts keep the physics and the laws
free of any import from here); its ``__post_init__``
checks every field and raises ``ValueError`` naming the field and value. The node declares one
ROS parameter per field from it, and every candidate set of values (at start and at each
change) is turned back into the dataclass, so the dataclass' checks are the node's checks: a
refused change leaves the old values in force and the reason goes back to the caller.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node

__all__ = ['param', 'ParamSpec', 'specs_of', 'declare_parameters', 'config_from_values',
           'fmt_value', 'ParameterBinding', 'check_overrides', 'help_text']


from ewb_runtime.config import config_from_values, param  # noqa: E402,F401 - re-exported


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: default, description, range, read-only."""

    name: str
    default: Any
    description: str
    read_only: bool = True
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    #: Accept a number or a string (``-p pad_mu:=0.6`` arrives as a double); the value is
    #: handed on as a string.
    number_or_string: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, read_only=self.read_only,
                                dynamic_typing=self.number_or_string)
        d.description = self.description
        if self.choices:
            d.description += f' One of: {", ".join(self.choices)}.'
        if self.range is not None and not isinstance(self.default, bool):
            lo, hi = self.range
            if isinstance(self.default, int):
                d.type = ParameterType.PARAMETER_INTEGER
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                d.type = ParameterType.PARAMETER_DOUBLE
                d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                             to_value=float(hi), step=0.0)]
        return d

    def normalise(self, value: Any) -> Any:
        """The value as the configuration expects it (numbers for a string field as text)."""
        if (self.number_or_string and isinstance(value, (int, float))
                and not isinstance(value, bool)):
            return repr(float(value))
        if isinstance(self.default, float) and isinstance(value, int) \
                and not isinstance(value, bool):
            return float(value)
        return value

    def check(self, value: Any) -> None:
        if self.choices and value not in self.choices:
            raise ValueError(f'{self.name}={value!r}: expected one of {", ".join(self.choices)}')
        if self.number_or_string and not isinstance(value, str):
            raise ValueError(f'{self.name}={value!r}: expected a number or a string')
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f'{self.name}={value!r}: must be finite')


def specs_of(cls: type, only: Iterable[str] | None = None,
             runtime: Iterable[str] = ()) -> list[ParamSpec]:
    """A ParamSpec per field of ``cls`` that carries a ``doc`` in its metadata.

    ``runtime`` names fields that may change at runtime besides those whose metadata says so.
    """
    wanted = None if only is None else set(only)
    also_runtime = set(runtime)
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if 'doc' not in meta or (wanted is not None and f.name not in wanted):
            continue
        if f.default is dataclasses.MISSING:
            raise TypeError(f'{cls.__name__}.{f.name}: a parameter needs a default')
        default = f.default
        if hints.get(f.name) is float and isinstance(default, int):
            default = float(default)
        out.append(ParamSpec(f.name, default, meta['doc'],
                             read_only=not (meta.get('runtime') or f.name in also_runtime),
                             range=meta.get('range'), choices=meta.get('choices'),
                             number_or_string=meta.get('number_or_string', False)))
    return out


#: Parameters rclpy declares itself on every node.
_RCLPY_OWN = ('use_sim_time', 'start_type_description_service')


def check_overrides(node: Node, specs: Iterable[ParamSpec]) -> None:
    """Judge the node's ``-p`` overrides before anything is declared, in the suite's words.

    A name the node does not declare is refused naming the closest declared one (rclpy would
    ignore it silently: a misspelled gain would run with its default); an integer literal for a
    float parameter is taken as that float (``-p lambda_per_s:=50``); a value of another type,
    out of range or not one of the choices is refused naming the parameter and the value.
    Raises ValueError (the process turns it into one line and exit code 2).
    """
    import difflib
    from rclpy.parameter import Parameter
    by_name = {s.name: s for s in specs}
    overrides = getattr(node, '_parameter_overrides', {})
    for name, override in list(overrides.items()):
        spec = by_name.get(name)
        if spec is None:
            if name in _RCLPY_OWN:
                continue
            close = difflib.get_close_matches(name, [*by_name, *_RCLPY_OWN], n=1, cutoff=0.5)
            hint = f'; did you mean {close[0]!r}?' if close else ''
            raise ValueError(f'-p {name}: not a parameter of this node{hint} (--help lists '
                             'them)')
        value = override.value
        if (isinstance(spec.default, float) and isinstance(value, int)
                and not isinstance(value, bool)):
            value = float(value)
            overrides[name] = Parameter(name, value=value)
        if spec.number_or_string:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise ValueError(f'-p {name}:={value!r}: expected a number or a string')
            continue
        kind = type(spec.default)
        if not (isinstance(value, kind) and isinstance(value, bool) == isinstance(
                spec.default, bool)):
            raise ValueError(f'-p {name}:={value!r}: expected {_kind_name(spec.default)} '
                             f'(the default is {fmt_value(spec.default) or repr("")})')
        spec.check(spec.normalise(value))
        if spec.range is not None and not isinstance(value, bool):
            lo, hi = spec.range
            if not lo <= value <= hi:
                raise ValueError(f'{name}={value!r}: must lie in [{lo:g}, {hi:g}]')


def _kind_name(value: Any) -> str:
    if isinstance(value, bool):
        return 'true or false'
    if isinstance(value, int):
        return 'an integer'
    if isinstance(value, float):
        return 'a number'
    if isinstance(value, str):
        return 'a string'
    return type(value).__name__


def declare_parameters(node: Node, specs: Iterable[ParamSpec],
                       validate: Callable[[dict[str, Any]], None],
                       apply: Callable[[dict[str, Any], dict[str, Any]], None] | None = None
                       ) -> dict[str, Any]:
    """Declare ``specs`` and install one callback that validates, then applies, changes.

    ``validate(candidate)`` gets the full set of values with the change applied and raises
    ``ValueError`` to refuse it. ``apply(candidate, changed)`` runs only for an accepted change.
    Returns the initial values (also validated; a ``ValueError`` there stops the node).
    """
    specs = list(specs)
    by_name = {s.name: s for s in specs}
    check_overrides(node, specs)
    for s in specs:
        node.declare_parameter(s.name, s.default, s.descriptor())
    values = {s.name: s.normalise(node.get_parameter(s.name).value) for s in specs}
    for s in specs:
        s.check(values[s.name])
    validate(dict(values))

    def on_set(params: list[Any]) -> SetParametersResult:
        candidate = dict(values)
        changed = {}
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            value = spec.normalise(p.value)
            try:
                spec.check(value)
            except ValueError as exc:
                return _refuse(node, str(exc))
            candidate[p.name] = value
            changed[p.name] = value
        if not changed:
            return SetParametersResult(successful=True)
        try:
            validate(candidate)
        except ValueError as exc:
            return _refuse(node, str(exc))
        values.update(changed)
        if apply is not None:
            apply(dict(candidate), changed)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


class ParameterBinding:
    """A node's parameters bound to its configuration dataclasses (declared once from them;
    see the module docstring).

    Parameters
    ----------
    node : Node
        The node.
    specs : iterable of ParamSpec
        Every parameter (:func:`specs_of` of the configurations).
    validate : callable
        ``validate(candidate)`` raises ValueError to refuse a set of values.
    apply : callable, optional
        ``apply(candidate, changed)`` for an accepted runtime change.
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec],
                 validate: Callable[[dict[str, Any]], None] | None = None,
                 apply: Callable[[dict[str, Any], dict[str, Any]], None] | None = None) -> None:
        self.specs = list(specs)
        self._apply = apply
        self.values = declare_parameters(node, self.specs, validate or (lambda v: None),
                                         self._changed)
        self._node = node

    def _changed(self, candidate: dict[str, Any], changed: dict[str, Any]) -> None:
        self.values.update(changed)
        if self._apply is not None:
            self._apply(candidate, changed)
        self._node.get_logger().info(f'parameters changed: {changed}')

    def config(self, cls: type, **extra: Any) -> Any:
        """The configuration ``cls`` built from the current values."""
        return config_from_values(cls, self.values, **extra)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]


def help_text(specs: Iterable[ParamSpec]) -> str:
    """Every parameter with its default, range and description (a node's ``--help``)."""
    lines = []
    for spec in specs:
        limits = (f' [{spec.range[0]:.12g}, {spec.range[1]:.12g}]' if spec.range
                  else f' {{{", ".join(spec.choices)}}}' if spec.choices else '')
        when = 'at start' if spec.read_only else 'also at runtime'
        default = fmt_value(spec.default) or "''"
        lines.append(f'  {spec.name} (default {default}{limits}; {when})\n'
                     f'      {spec.description}')
    return '\n'.join(lines)


def _refuse(node: Node, reason: str) -> SetParametersResult:
    node.get_logger().warn(f'parameter change refused: {reason}')
    return SetParametersResult(successful=False, reason=reason)


def fmt_value(v: Any) -> str:
    """A diagnostics value as text: floats at full precision, everything else as str."""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)
