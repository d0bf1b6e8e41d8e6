"""Write and read the runner's artefacts: ``trace.csv`` and ``metrics.json``.

``trace.csv`` holds :data:`~ewb_sim.metrics.TRACE_COLUMNS` in that order, then each optional
column of :data:`OPTIONAL_COLUMNS` that its source kept (today ``clamp_force_hat_N``, the law's
encoder-only clamp-force estimate: ``ewb-sim run`` and a bag's controller keep it). A reader
that asks for the nine columns gets them whatever follows.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ewb_sim.metrics import TRACE_COLUMNS, Trace

__all__ = ['write_trace_csv', 'read_trace_csv', 'write_metrics_json', 'OPTIONAL_COLUMNS',
           'trace_header']

#: Columns after :data:`TRACE_COLUMNS`, in this order, each only if the trace has it (a Trace
#: attribute of the same name that is not None).
OPTIONAL_COLUMNS = ('clamp_force_hat_N',)


def trace_header(trace: Trace) -> tuple[str, ...]:
    """The columns :func:`write_trace_csv` writes for ``trace``."""
    return TRACE_COLUMNS + tuple(n for n in OPTIONAL_COLUMNS if getattr(trace, n) is not None)


def write_trace_csv(path: Path, trace: Trace) -> None:
    header = trace_header(trace)
    data = np.column_stack([getattr(trace, n) for n in header])
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in data:
            # repr-precision floats so a re-read trace reproduces the metrics exactly.
            w.writerow(['' if math.isnan(v) else repr(float(v)) for v in row])


def read_trace_csv(path: Path, columns: Sequence[str] = TRACE_COLUMNS) -> np.ndarray:
    """The trace as an (n, len(columns)) array in the order of ``columns`` (empty cells are NaN).

    The file must begin with :data:`TRACE_COLUMNS`; after them only :data:`OPTIONAL_COLUMNS` may
    follow, in their order. ``ValueError`` for any other header, or for a column asked for that
    the file does not have.
    """
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = tuple(next(reader))
        extra = header[len(TRACE_COLUMNS):]
        if header[:len(TRACE_COLUMNS)] != TRACE_COLUMNS or extra != tuple(
                n for n in OPTIONAL_COLUMNS if n in extra):
            raise ValueError(f'{path}: columns {list(header)} are not {list(TRACE_COLUMNS)} '
                             f'and optionally {list(OPTIONAL_COLUMNS)}')
        missing = [n for n in columns if n not in header]
        if missing:
            raise ValueError(f'{path}: no column {", ".join(missing)} (it has {list(header)})')
        rows = [[float(v) if v else math.nan for v in row] for row in reader]
    data = np.asarray(rows, dtype=float).reshape(-1, len(header))
    return data[:, [header.index(n) for n in columns]]


def write_metrics_json(path: Path, metrics: dict[str, Any]) -> None:
    path.write_text(json.dumps(metrics, indent=2, sort_keys=False) + '\n')
