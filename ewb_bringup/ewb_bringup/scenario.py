"""A bringup scenario: which corners, each with its own validated :class:`RunSpec`.

Per-corner values are written ``fl=0.6,fr=0.6,rl=0.3,rr=0.3`` (a corner not named gets the
default); a plain value applies to every corner. Profile specs may contain commas themselves
(``fl=sine:0.35,0.1,0.5,fr=0.3``): a value runs until the next ``corner=``.
"""

from __future__ import annotations

import argparse
import copy
import re
from typing import Callable

from ewb_msgs_py.names import CORNERS
from ewb_sim.spec import RunSpec, SpecError, spec_from_args

__all__ = ['per_corner', 'corner_list', 'corner_specs']

_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def corner_list(text: str) -> list[str]:
    """``'fl,fr,rl,rr'`` -> names; ``''`` -> one corner without a namespace (``['']``)."""
    names = [c.strip().strip('/') for c in text.split(',') if c.strip()]
    for n in names:
        if not _NAME.fullmatch(n):
            raise SpecError(f'--corners: {n!r} is not a valid namespace name')
    if len(set(names)) != len(names):
        raise SpecError(f'--corners={text!r}: a corner is named twice')
    return names or ['']


def per_corner(option: str, text: str | None, corners: list[str]) -> dict[str, str | None]:
    """The value of ``option`` for each corner (None: the option's default)."""
    if text is None:
        return {c: None for c in corners}
    keys = '|'.join(re.escape(c) for c in [*corners, *CORNERS] if c)
    marks = list(re.finditer(rf'(?:^|,)({keys})=', text)) if keys else []
    if not marks or marks[0].start() != 0:
        return {c: text for c in corners}
    out: dict[str, str | None] = {c: None for c in corners}
    for i, m in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        name, value = m.group(1), text[m.end():end]
        if name not in out:
            raise SpecError(f'{option}={text!r}: {name!r} is not one of --corners '
                            f'{",".join(corners)}')
        if not value:
            raise SpecError(f'{option}={text!r}: no value for {name}')
        out[name] = value
    return out


def corner_specs(args: argparse.Namespace, corners: list[str],
                 options: dict[str, Callable[[str], object]]) -> dict[str, RunSpec]:
    """One validated RunSpec per corner; ``options`` maps attribute name -> value parser."""
    values = {name: per_corner('--' + name.replace('_', '-'), getattr(args, name), corners)
              for name in options}
    specs = {}
    for c in corners:
        a = copy.copy(args)
        for name, parse in options.items():
            v = values[name][c]
            try:
                setattr(a, name, None if v is None else parse(v))
            except ValueError:
                raise SpecError(f'--{name.replace("_", "-")}={v!r}'
                                f'{" for " + c if c else ""}: not a valid value') from None
        try:
            specs[c] = spec_from_args(a)
        except SpecError as exc:
            raise SpecError(f'{c}: {exc}' if c else str(exc)) from None
    return specs
