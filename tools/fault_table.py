"""The fault table of docs/failsafe.md: every fault of tests/test_faults.py, in simulated time.

Usage: .venv/bin/python tools/fault_table.py [--only NAME_PART] [--json FILE]

Each row is one ``ewb-sim run SCENARIO --fault SPEC`` - the supervised corner loop offline,
which a lockstep run through the nodes equals exactly (the test asserts it for every row) - so
every figure is the same on every run and every machine. The cases and the scenario are the
test's own (read from tests/test_faults.py), so the table cannot drift from what is tested.

Columns: the largest clamp force of the run; when the driver released (its fail-safe entry, the
plant's ``command`` ERROR) and each other ERROR, counted from the fault that caused it (the
latest fault of the schedule that started before it); and what the clamp force did: at the
fault, its peak after it, when it fell below 2 % of the demand, and at the end of the run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ewb_runtime.faults import parse_faults
from ewb_testing import offline

REPO = Path(__file__).resolve().parents[1]
#: Runs beside the test's cases that show a whole release profile (the test's own release
#: tests run these): a stale demand's hold and ramp outlast the cases' 0.8 s.
EXTRA = {'demand player killed, a longer run: the hold, then the ramp': SimpleNamespace(
    fault='kill:demand@0.3', scenario=('--mu', '0.35', '--force', '20000', '--duration', '2.2'))}
#: A clamp force below this share of the demand is released.
RELEASED_SHARE = 0.02


def load_cases() -> tuple[dict[str, Any], tuple[str, ...]]:
    """The fault cases and the scenario of tests/test_faults.py."""
    sys.path.insert(0, str(REPO / 'tests'))
    spec = importlib.util.spec_from_file_location('test_faults', REPO / 'tests' /
                                                  'test_faults.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module        # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module.CASES, module.SCENARIO


def _demand(scenario: tuple[str, ...]) -> float:
    return float(scenario[scenario.index('--force') + 1])


def figures(name: str, case: Any, nominal: np.ndarray | None, out: Path) -> dict[str, Any]:
    """The row of one case (``nominal``: the fault-free run's clamp force in the case's
    scenario, None if it has another)."""
    run = offline(out, *case.scenario, '--fault', case.fault).check()
    fig = run.figures
    t, force = run.column('t'), run.column('clamp_force_N')
    starts = sorted(f.start_s for f in parse_faults(case.fault))
    first = starts[0]

    def cause(at: float) -> float:
        """The latest fault start at or before ``at``: the fault that made the ERROR."""
        return max(s for s in starts if s <= at + 1e-12)

    # Times are nanosecond stamps: an onset at the fault's instant is 0, not a float's -0.
    onsets = {k: (v, round(v - cause(v), 9) + 0.0) for k, v in sorted(fig['onsets_s'].items())}
    demand = _demand(case.scenario)
    after = t >= first
    row: dict[str, Any] = {
        'fault': name, 'spec': case.fault, 'scenario': ' '.join(case.scenario),
        'demand_N': demand,
        'max_clamp_force_N': float(np.max(force)),
        'onsets': onsets,
        'same_as_fault_free': bool(nominal is not None and len(force) == len(nominal)
                                   and np.array_equal(force, nominal)),
        'rows': int(len(t)), 't_end_s': float(t[-1]),
        'force_at_fault_N': float(np.interp(first, t, force)),
        'peak_after_fault_N': float(np.max(force[after])) if np.any(after) else math.nan,
        'lowest_after_fault_N': float(np.min(force[after])) if np.any(after) else math.nan,
        'end_force_N': float(force[-1]),
        'failsafe_periods': fig['counts'].get('plant', {}).get('failsafe_periods'),
        'killed': fig['killed'],
    }
    low = np.flatnonzero(after & (np.abs(force) < RELEASED_SHARE * demand))
    row['released_after_s'] = float(t[low[0]] - first) if len(low) else None
    return row


def _kn(v: float) -> str:
    return '-' if v is None or not math.isfinite(v) else f'{v / 1e3:.2f}'


def _ms(v: float | None) -> str:
    return '-' if v is None else f'{v * 1e3:.0f}'


def profile(row: dict[str, Any], demand: float) -> str:
    """What the clamp force did after the fault, in words."""
    if row['same_as_fault_free']:
        return 'unchanged: every sample equals the fault-free run'
    if 'plant' in row['killed']:
        return f'the plant is gone: its trace ends at {row["t_end_s"]:.3f} s'
    parts = [f'{_kn(row["force_at_fault_N"])} kN at the fault',
             f'peak {_kn(row["peak_after_fault_N"])} kN',
             f'lowest {_kn(row["lowest_after_fault_N"])} kN']
    if row['released_after_s'] is not None:
        parts.append(f'below {RELEASED_SHARE * demand / 1e3:g} kN after '
                     f'{_ms(row["released_after_s"])} ms')
    parts.append(f'{_kn(row["end_force_N"])} kN at the end ({row["t_end_s"]:.1f} s)')
    return ', '.join(parts)


def table(rows: list[dict[str, Any]], scenario: str) -> str:
    lines = ['| fault (`--fault`) | max clamp force, kN | driver releases, ms after the fault '
             '| ERROR onsets, ms after the fault (s of simulated time) | clamp force after '
             'the fault |', '|---|---|---|---|---|']
    for r in rows:
        release = r['onsets'].get('plant:command')
        driver = '-'
        if release:
            driver = f'{_ms(release[1])}'
            if r['failsafe_periods']:
                driver += f' (releasing for {r["failsafe_periods"]} periods)'
        errors = '; '.join(f'{k} {_ms(a)} ({v:.3f})' for k, (v, a) in r['onsets'].items()
                           if k != 'plant:command') or '-'
        own = '' if r['scenario'] == scenario else f'; `{r["scenario"]}`'
        lines.append(f'| {r["fault"]} (`{r["spec"]}`{own}) | {_kn(r["max_clamp_force_N"])} | '
                     f'{driver} | {errors} | '
                     f'{profile(r, r["demand_N"])} |')
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--only', default='', help='only the cases whose name contains this')
    parser.add_argument('--json', default=None, metavar='FILE', help='also write the rows')
    args = parser.parse_args()
    cases, scenario = load_cases()
    cases = {**cases, **EXTRA}
    names = [n for n in cases if args.only in n]
    with tempfile.TemporaryDirectory() as tmp:
        nominal = offline(Path(tmp) / 'nominal', *scenario).check().column('clamp_force_N')
        rows = [figures(n, cases[n], nominal if cases[n].scenario == scenario else None,
                        Path(tmp) / f'case{i}') for i, n in enumerate(names)]
    print(f'Scenario: `ewb-sim run {" ".join(scenario)}` (simulated time, 1 kHz), but where a '
          'row names its own\n')
    print(table(rows, ' '.join(scenario)))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
