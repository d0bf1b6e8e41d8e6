"""A scenario through the nodes and offline, and the comparison of the two.

:func:`bringup` starts ``ewb-bringup`` (every node a process, real DDS, on a private domain) and
:func:`offline` ``ewb-sim run``, with the same command-line options; each leaves its outputs in
its directory and returns a :class:`Run`. In lockstep the two are the same run: every column
of the trace equal to 1e-9 relative, the same fault figures exactly (:func:`assert_same_run`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import TRACE_COLUMNS

__all__ = ['Run', 'bringup', 'offline', 'assert_same_run', 'assert_same_figures',
           'TRACE_COLUMNS_COMPARED']

BIN = Path(sys.executable).parent
#: The trace columns a ROS run and an offline one hold alike (the encoder columns of a ROS
#: trace are what the encoder published; offline they are the true state).
TRACE_COLUMNS_COMPARED = ('demand_N', 'clamp_force_N', 'voltage_V', 'mu_hat', 'current_A',
                          'mu_true')


@dataclasses.dataclass
class Run:
    """What one run left: its exit code, output, and the files in ``out``."""

    out: Path
    returncode: int
    stdout: str
    stderr: str
    command: list[str]

    def check(self) -> 'Run':
        """The run, if it succeeded; AssertionError with its output otherwise."""
        assert self.returncode == 0, (f'{" ".join(self.command)} exited {self.returncode}:\n'
                                      f'{self.stdout[-2000:]}\n{self.stderr[-2000:]}')
        return self

    @property
    def trace(self) -> np.ndarray:
        """``trace.csv`` as an (n, 9) array in :data:`ewb_sim.metrics.TRACE_COLUMNS` order."""
        return read_trace_csv(self.out / 'trace.csv')

    def column(self, name: str) -> np.ndarray:
        return self.trace[:, TRACE_COLUMNS.index(name)]

    @property
    def metrics(self) -> dict[str, Any]:
        return dict(json.loads((self.out / 'metrics.json').read_text()))

    @property
    def figures(self) -> dict[str, Any]:
        """``faults.json``: the fault figures (largest clamp force, ERROR onsets, counters)."""
        return dict(json.loads((self.out / 'faults.json').read_text()))

    def given_up_waits(self) -> list[str]:
        """The nodes' log lines where a lockstep wait ran out of patience and went on without
        what it awaited: the one path of a lockstep run that depends on the wall clock, so a
        run that took it proves nothing about determinism (empty for a sound run)."""
        return [line.strip() for log in sorted(self.out.glob('*.log'))
                for line in log.read_text(errors='replace').splitlines()
                if 'going on without it' in line]

    def onset(self, key: str) -> float | None:
        """When ``role:condition`` (e.g. ``plant:command``) first reached ERROR, s."""
        return self.figures['onsets_s'].get(key)


def _run(command: list[str], out: Path, env: dict[str, str] | None, timeout: float) -> Run:
    r = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL, env=env)
    return Run(out, r.returncode, r.stdout, r.stderr, command)


def bringup(out: Path, *args: str, domain: int | None = None, timeout: float = 300.0,
            env: dict[str, str] | None = None, plot: bool = False) -> Run:
    """``ewb-bringup ARGS --out OUT`` (lockstep unless ARGS say ``--mode realtime``), on DDS
    domain ``domain`` (default: the environment's), discovery on this host only; ``plot``:
    also its plot.png."""
    e = dict(os.environ if env is None else env)
    if domain is not None:
        e['ROS_DOMAIN_ID'] = str(domain)
    e.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    command = [str(BIN / 'ewb-bringup'), *args, '--out', str(out), '--overwrite',
               '--timeout', str(max(30.0, timeout - 10.0)), *([] if plot else ['--no-plot'])]
    return _run(command, out, e, timeout)


def offline(out: Path, *args: str, timeout: float = 120.0,
            env: dict[str, str] | None = None) -> Run:
    """``ewb-sim run ARGS --out OUT --no-plot`` (``env``: its environment, e.g. a PYTHONPATH
    that finds a plug-in law)."""
    return _run([str(BIN / 'ewb-sim'), 'run', *args, '--out', str(out), '--no-plot',
                 '--overwrite'], out, env, timeout)


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    both_nan = np.isnan(a) & np.isnan(b)
    scale = np.maximum(np.abs(b), 1e-6 * (np.nanmax(np.abs(b)) if np.any(~np.isnan(b))
                                          else 1.0))
    with np.errstate(invalid='ignore'):
        err = np.where(both_nan, 0.0, np.abs(a - b) / np.where(scale > 0, scale, 1.0))
    return float(np.max(np.where(np.isnan(err), math.inf, err), initial=0.0))


def assert_same_run(ros: Run, off: Run, columns: Iterable[str] = TRACE_COLUMNS_COMPARED,
                    rtol: float = 1e-9) -> None:
    """Every row of both traces, each of ``columns`` within ``rtol`` relative (a NaN must be
    a NaN in both: a period without an estimate)."""
    a, b = ros.trace, off.trace
    assert a.shape == b.shape, f'traces of {a.shape[0]} and {b.shape[0]} rows'
    for name in columns:
        i = TRACE_COLUMNS.index(name)
        err = _relative_error(a[:, i], b[:, i])
        if err > rtol:
            bad = np.flatnonzero(~np.isclose(a[:, i], b[:, i], rtol=rtol, atol=0.0,
                                             equal_nan=True))
            raise AssertionError(f'{name}: relative difference {err:.3g} > {rtol:g} first at '
                                 f't = {a[bad[0], 0]:.4f} s ({a[bad[0], i]!r} against '
                                 f'{b[bad[0], i]!r})')


def assert_same_figures(ros: Run, off: Run, skip_counts: Sequence[str] = ()) -> None:
    """The fault figures alike: onsets exactly, the largest clamp force to 1e-9, the counters
    exactly (but ``skip_counts``, ``role.counter``)."""
    a, b = ros.figures, off.figures
    assert a['faults'] == b['faults'] and a['killed'] == b['killed'], (a, b)
    assert a['onsets_s'] == b['onsets_s'], f"onsets {a['onsets_s']} against {b['onsets_s']}"
    for corner, force in b['max_clamp_force_N'].items():
        assert math.isclose(a['max_clamp_force_N'][corner], force, rel_tol=1e-9), (corner,)
    for role, counts in b['counts'].items():
        for key, value in counts.items():
            if f'{role}.{key}' in skip_counts:
                continue
            assert a['counts'][role][key] == value, (f'{role}.{key}: {a["counts"][role][key]} '
                                                     f'against {value}')
