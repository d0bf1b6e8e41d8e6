"""Write and read the runner's artefacts: ``trace.csv`` and ``metrics.json``."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ewb_sim.metrics import TRACE_COLUMNS, Trace

__all__ = ['write_trace_csv', 'read_trace_csv', 'write_metrics_json']


def write_trace_csv(path: Path, trace: Trace) -> None:
    data = trace.columns()
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(TRACE_COLUMNS)
        for row in data:
            # repr-precision floats so a re-read trace reproduces the metrics exactly.
            w.writerow(['' if math.isnan(v) else repr(float(v)) for v in row])


def read_trace_csv(path: Path) -> np.ndarray:
    """The trace as an (n, 9) array in :data:`TRACE_COLUMNS` order (empty cells are NaN)."""
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = next(reader)
        if tuple(header) != TRACE_COLUMNS:
            raise ValueError(f'{path}: columns {header} are not {list(TRACE_COLUMNS)}')
        rows = [[float(v) if v else math.nan for v in row] for row in reader]
    return np.asarray(rows, dtype=float).reshape(-1, len(TRACE_COLUMNS))


def write_metrics_json(path: Path, metrics: dict[str, Any]) -> None:
    path.write_text(json.dumps(metrics, indent=2, sort_keys=False) + '\n')
