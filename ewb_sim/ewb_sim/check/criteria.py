"""One criterion of the battery: a figure, its limit, the verdict, and how to rerun the case."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

__all__ = ['Limit', 'Criterion', 'fmt']


@dataclasses.dataclass(frozen=True)
class Limit:
    """``figure OP value`` (``<=``, ``>=``, ``==``), or within ``[low, high]`` (``in``)."""

    op: str
    value: float
    high: float = math.nan

    def passes(self, figure: float | None) -> bool:
        """A figure that is None or not finite never passes."""
        if figure is None or not math.isfinite(figure):
            return False
        if self.op == '<=':
            return figure <= self.value
        if self.op == '>=':
            return figure >= self.value
        if self.op == '==':
            return figure == self.value
        return self.value <= figure <= self.high

    def text(self, digits: str) -> str:
        if self.op == 'in':
            return f'in [{fmt(self.value, digits)}, {fmt(self.high, digits)}]'
        return f'{self.op} {fmt(self.value, digits)}'


def fmt(value: float | None, digits: str = '.4g') -> str:
    """A figure as the report prints it (``digits``: a format spec)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'none'
    if isinstance(value, float) and math.isinf(value):
        return 'inf' if value > 0 else '-inf'
    return format(value, digits)


@dataclasses.dataclass
class Criterion:
    """A scored criterion (``report.json``'s entries; :meth:`as_json`).

    ``figure`` is None where the case gives none (a run that never settled, a ratio to a
    bound it cannot be compared with); ``detail`` then says why, and the criterion fails.
    ``plot`` is the PNG of the criterion's worst run, ``reference_figure`` the suite's asmc's
    figure for the same case.
    """

    name: str
    group: str
    title: str                       #: the quantity, in words ("overshoot")
    case: str                        #: where ("mu_p 0.6, 30 kN step")
    figure: float | None
    limit: Limit
    unit: str
    rerun: str
    why: str                         #: what the criterion guards and why its limit
    digits: str = '.4g'
    detail: str = ''
    reference_figure: float | None = None
    plot: str | None = None

    @property
    def passed(self) -> bool:
        return self.limit.passes(self.figure)

    @property
    def limit_text(self) -> str:
        """The limit with its unit: ``<= 0.250 s``."""
        return f'{self.limit.text(self.digits)} {self.unit}'.rstrip()

    def show(self, value: float | None) -> str:
        """A figure of this criterion with its unit ('none' for None)."""
        return 'none' if value is None else f'{fmt(value, self.digits)} {self.unit}'.rstrip()

    def sentence(self) -> str:
        """What the verdict is, in words: ``overshoot 7.3 % at mu_p 0.6, 30 kN step: limit
        <= 1 %``."""
        what = self.show(self.figure) if self.figure is not None else 'not defined'
        extra = f' ({self.detail})' if self.detail else ''
        return f'{self.title} {what} at {self.case}{extra}: limit {self.limit_text}'

    def as_json(self) -> dict[str, Any]:
        def num(v: float | None) -> float | None:
            return v if v is not None and math.isfinite(v) else None
        return {'name': self.name, 'figure': num(self.figure),
                'limit': self.limit_text, 'pass': self.passed,
                'rerun': self.rerun, 'unit': self.unit, 'group': self.group,
                'title': self.title, 'case': self.case,
                'reference_figure': num(self.reference_figure), 'why': self.why,
                'detail': self.detail, 'plot': self.plot,
                'limit_op': self.limit.op, 'limit_value': self.limit.value,
                **({'limit_high': self.limit.high} if self.limit.op == 'in' else {})}
