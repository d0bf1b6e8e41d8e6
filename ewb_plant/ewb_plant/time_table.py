"""Time tables read from CSV: the one reader behind every ``csv:PATH`` profile.

Pad friction (``t,pad_mu``), clamp-force demand (``t,clamp_force_N``) and the open-loop voltage
(``t,voltage_V``) all come as a column ``t`` in seconds and one value column. Errors name the
line and leave the context (which option, which file) to the caller.
"""

from __future__ import annotations

import csv
import math
import os

import numpy as np

__all__ = ['read_time_table']


#: A time table larger than this is not one (a profile of 1e6 rows is ~20 MB).
MAX_BYTES = 64 * 1024 * 1024


def read_time_table(path: str, column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, values)`` from the CSV at ``path``: finite, at least one row, t strictly increasing.

    Raises ``ValueError`` naming the file and the reason for anything that is not such a table
    (missing, a directory, binary, a line the csv module refuses, bad values); the file is only
    read.
    """
    rows: list[tuple[float, float]] = []
    try:
        size = os.stat(path).st_size
        if size > MAX_BYTES:
            raise ValueError(f'{path}: {size} bytes, more than a time table ({MAX_BYTES})')
        with open(path, newline='', encoding='utf-8') as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or not {'t', column} <= set(reader.fieldnames):
                raise ValueError(f"{path}: needs columns 't' and {column!r}")
            for lineno, row in enumerate(reader, start=2):
                try:
                    t_s, value = float(row['t']), float(row[column])
                except (TypeError, ValueError):
                    raise ValueError(f'{path}: line {lineno}: not a number') from None
                if not (math.isfinite(t_s) and math.isfinite(value)):
                    raise ValueError(f'{path}: line {lineno}: t={t_s}, {column}={value}: '
                                     'values must be finite')
                rows.append((t_s, value))
    except OSError as exc:
        raise ValueError(f'{path}: {exc.strerror or exc}') from None
    except UnicodeDecodeError:
        raise ValueError(f'{path}: not a text (UTF-8) file') from None
    except csv.Error as exc:
        raise ValueError(f'{path}: not a CSV table: {exc}') from None
    if not rows:
        raise ValueError(f'{path}: no rows')
    t = np.array([r[0] for r in rows])
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{path}: t must be strictly increasing')
    return t, np.array([r[1] for r in rows])
