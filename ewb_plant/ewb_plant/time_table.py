"""Time tables read from CSV: the one reader behind every ``csv:PATH`` profile.

Pad friction (``t,pad_mu``), clamp-force demand (``t,clamp_force_N``) and the open-loop voltage
(``t,voltage_V``) all come as a column ``t`` in seconds and one value column. Errors name the
line and leave the context (which option, which file) to the caller.
"""

from __future__ import annotations

import csv
import math

import numpy as np

__all__ = ['read_time_table']


def read_time_table(path: str, column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, values)`` from the CSV at ``path``: finite, at least one row, t strictly increasing.

    Raises ``ValueError`` for bad content; ``OSError`` from opening the file passes through.
    """
    rows: list[tuple[float, float]] = []
    with open(path, newline='') as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or not {'t', column} <= set(reader.fieldnames):
            raise ValueError(f"needs columns 't' and {column!r}")
        for lineno, row in enumerate(reader, start=2):
            try:
                t_s, value = float(row['t']), float(row[column])
            except (TypeError, ValueError):
                raise ValueError(f'line {lineno}: not a number: {row}') from None
            if not (math.isfinite(t_s) and math.isfinite(value)):
                raise ValueError(f'line {lineno}: t={t_s}, {column}={value}: values must be '
                                 'finite')
            rows.append((t_s, value))
    if not rows:
        raise ValueError('no rows')
    t = np.array([r[0] for r in rows])
    if np.any(np.diff(t) <= 0):
        raise ValueError('t must be strictly increasing')
    return t, np.array([r[1] for r in rows])
