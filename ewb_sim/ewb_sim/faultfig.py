"""A fault run's figures (``faults.json``), computed alike for an offline and a ROS run.

Plain Python and numpy. The figures a fault is judged by: the largest clamp force, when each
node's conditions first reached ERROR (its *onsets*, in simulated time), how long after the
first fault each came, and the nodes' counters. An offline run (``ewb-sim run --fault``) and a
lockstep ROS run (``ewb-bringup --fault``) of the same schedule give the same figures, exactly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ewb_controller.core import CONTROLLER_COUNTERS
from ewb_plant.core import PLANT_COUNTERS
from ewb_runtime.faults import parse_faults
from ewb_sim.metrics import Trace

__all__ = ['fault_figures', 'write_fault_figures', 'ROLES', 'COUNTERS']

#: The nodes of a corner, as the figures name them.
ROLES = ('plant', 'controller', 'demand')
#: The counters compared between runs, per role (the cores' own).
COUNTERS = {'plant': PLANT_COUNTERS, 'controller': CONTROLLER_COUNTERS,
            'demand': ('dropped_samples', 'repeated_samples', 'bad_samples', 'extra_samples',
                       'clock_jumps')}


def fault_figures(faults: tuple[str, ...] | list[str], seed: int, traces: Mapping[str, Trace],
                  onsets: Mapping[str, float], counts: Mapping[str, Mapping[str, int]],
                  killed: list[str] | None = None) -> dict[str, Any]:
    """The figures of one run. ``traces`` by corner; ``onsets`` keyed
    ``[corner/]role:condition`` (simulated time, s); ``counts`` keyed ``[corner/]role``."""
    schedule = parse_faults(list(faults))
    first = min((f.start_s for f in schedule), default=math.nan)
    out: dict[str, Any] = {'faults': [str(f) for f in schedule], 'fault_seed': seed}
    out['max_clamp_force_N'] = {c: float(np.nanmax(t.clamp_force_N)) if len(t.t) else None
                                for c, t in traces.items()}
    out['onsets_s'] = dict(sorted(onsets.items()))
    out['after_first_fault_s'] = {k: v - first for k, v in sorted(onsets.items())
                                  if math.isfinite(first)}
    dead = set(killed or [])
    # A killed node's counters died with it (its last status is older than its end).
    out['counts'] = {k: {c: int(v[c]) for c in COUNTERS[k.split('/')[-1]] if c in v}
                     for k, v in sorted(counts.items())
                     if k.split('/')[-1] in COUNTERS and k not in dead}
    out['killed'] = sorted(dead)
    return out


def write_fault_figures(path: Path, figures: dict[str, Any]) -> None:
    path.write_text(json.dumps(figures, indent=2, sort_keys=False) + '\n')
