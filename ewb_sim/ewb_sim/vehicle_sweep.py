"""``ewb-sim sweep --vehicle``: campaigns of straight-line stops of the car on Dask.

A campaign crosses road surfaces and initial speeds with samples of the four corners' pad
friction mu_p and screw efficiency eta_p, each corner its own, drawn uniformly from
``--mu-spread LO:HI`` and ``--eta-spread LO:HI`` by numpy's PCG64 seeded with ``--seed``
(first the (samples, 4) pad frictions, then the (samples, 4) efficiencies, corners fl, fr,
rl, rr). Stop ``i * G + g`` is sample i on grid point g of surfaces x speeds (G points, the
speeds varying fastest), so each sample of corners brakes on every surface and speed. Every
other option of the stop is ``ewb-sim vehicle``'s and is the same for all stops.

It runs on the machinery of :mod:`ewb_sim.sweep` (chunks as Dask tasks, an embedded cluster or
``--scheduler``, resume from ``DIR/chunks/<hash>/``). Output: ``DIR/results.parquet``, one row
per stop with the surface, the speed, the eight drawn values, every figure of
:func:`ewb_vehicle.metrics.stop_metrics` (per-corner ones as ``<name>_<corner>``), the pass of
each acceptance criterion and the ``ewb-sim vehicle`` command that re-runs the stop exactly;
``DIR/summary.json``, per surface and speed the distribution (median, 5th and 95th percentile,
worst) of the key figures, the pass rates, and the worst stops with their commands.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shlex
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ewb_sim.spec import SpecError
from ewb_sim.sweep import WORST_ROWS, Criterion, Progress, run_chunks
from ewb_vehicle.params import CORNERS

__all__ = ['VehicleSweep', 'ACCEPTANCE', 'ASPHALT_ONLY', 'DISTRIBUTION_METRICS',
           'DRAWN_COLUMNS', 'VEHICLE_OPTIONS', 'SWEEP_SKIPS', 'vehicle_sweep_from_args',
           'run_vehicle_sweep', 'run_vehicle_chunk', 'vehicle_command', 'main_vehicle_sweep']

#: The acceptance of a stop (docs/vehicle.md): MFDD >= 0.92 mu_peak g and a stopping distance
#: <= 1.15 x the ideal (on asphalt), no wheel locked beyond 100 ms, every clamp force <= 60 kN.
ACCEPTANCE = (
    Criterion('mfdd_to_peak', False, '>=', 0.92, '>= 0.92'),
    Criterion('distance_to_ideal', False, '<=', 1.15, '<= 1.15'),
    Criterion('longest_lock_s', False, '<=', 0.1, '<= 0.1'),
    Criterion('max_clamp_force_N', False, '<=', 60000.0, '<= 60000'),
)
#: Criteria that hold on asphalt only (null, not judged, elsewhere).
ASPHALT_ONLY = ('mfdd_to_peak', 'distance_to_ideal')
#: The figures summary.json gives the distribution of, per surface and speed.
DISTRIBUTION_METRICS = ('stopping_distance_m', 'ideal_distance_m', 'distance_to_ideal',
                        'mfdd_to_peak', 'longest_lock_s', 'max_clamp_force_N')
#: Per-corner figures of stop_metrics and their columns.
_PER_CORNER = {'longest_lock_per_wheel_s': 'longest_lock_{}_s', 'slip_rms': 'slip_rms_{}',
               'max_clamp_force_N': 'max_clamp_force_{}_N'}
#: ``ewb-sim vehicle`` options a campaign draws or fixes itself.
SWEEP_SKIPS = ('--surface', '--surface-left', '--surface-right', '--surface-change',
               '--speed-kmh', '--mu', '--eta', '--fault', '--fault-seed')
#: The options of the stop a campaign passes on unchanged (argparse destinations).
VEHICLE_OPTIONS = ('abs', 'pedal', 'distribution', 'tyre', 'speed_term', 'actuator',
                   'controller', 'reference', 'sliding_law', 'aero', 'rolling', 'sensor_teeth',
                   'vehicle_params', 'params', 'rate', 'max_time')
DEFAULT_CHUNK = 4


#: The drawn values' columns.
DRAWN_COLUMNS = tuple(f'{name}_{c}' for name in ('pad_mu', 'screw_efficiency')
                      for c in CORNERS)


def _fail(option: str, value: Any, reason: str) -> SpecError:
    return SpecError(f'{option}={value!r}: {reason}')


@dataclasses.dataclass(frozen=True)
class VehicleSweep:
    """A vehicle campaign: surfaces x speeds x ``samples`` draws of the corners."""

    surfaces: tuple[str, ...]
    speeds_kmh: tuple[float, ...]
    mu_spread: tuple[float, float]
    eta_spread: tuple[float, float]
    samples: int
    seed: int
    base: tuple[tuple[str, Any], ...]      #: the stop's other options (VEHICLE_OPTIONS)
    chunk: int = DEFAULT_CHUNK

    @property
    def grid(self) -> list[tuple[str, float]]:
        return [(s, v) for s in self.surfaces for v in self.speeds_kmh]

    @property
    def total(self) -> int:
        return self.samples * len(self.grid)

    def digest(self) -> str:
        """Hash of everything that decides the rows (resume key)."""
        doc = {'vehicle': True, 'surfaces': self.surfaces, 'speeds_kmh': self.speeds_kmh,
               'mu_spread': self.mu_spread, 'eta_spread': self.eta_spread,
               'samples': self.samples, 'seed': self.seed, 'base': self.base,
               'chunk': self.chunk}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()
                              ).hexdigest()[:16]

    def draws(self) -> tuple[np.ndarray, np.ndarray]:
        """The (samples, 4) pad frictions and screw efficiencies (fl, fr, rl, rr)."""
        rng = np.random.default_rng(self.seed)
        mu = rng.uniform(self.mu_spread[0], self.mu_spread[1], (self.samples, 4))
        eta = rng.uniform(self.eta_spread[0], self.eta_spread[1], (self.samples, 4))
        return mu, eta

    def options(self) -> list[dict[str, Any]]:
        """Every stop's options as ``ewb_vehicle.spec.spec_from_options`` reads them."""
        mu, eta = self.draws()
        rows = []
        for i in range(self.samples):
            for surface, speed in self.grid:
                rows.append({**dict(self.base), 'surface': surface, 'speed_kmh': speed,
                             'mu': _per_corner_text(mu[i]), 'eta': _per_corner_text(eta[i])})
        return rows


def _per_corner_text(values: np.ndarray) -> str:
    # repr round-trips a float exactly: the rerun command brakes with the drawn values.
    return ','.join(f'{c}={float(v)!r}' for c, v in zip(CORNERS, values))


def _spread(option: str, text: Any) -> tuple[float, float]:
    parts = str(text).split(':')
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise _fail(option, text, 'expected LO:HI, two numbers') from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _fail(option, text, 'the bounds must be finite')
    if not lo <= hi:
        raise _fail(option, text, 'empty range (needs LO <= HI)')
    return lo, hi


def _list(option: str, text: Any) -> list[str]:
    items = [t.strip() for t in str(text).split(',')]
    if not all(items):
        raise _fail(option, text, 'expected a comma-separated list without empty items')
    if len(set(items)) != len(items):
        raise _fail(option, text, 'an item is given twice')
    return items


def _whole(option: str, value: Any, low: int) -> int:
    try:
        number = int(str(value))
    except ValueError:
        number = low - 1
    if number < low:
        raise _fail(option, value, f'must be a whole number >= {low}')
    return number


def vehicle_sweep_from_args(args: Any) -> VehicleSweep:
    """The validated campaign of ``ewb-sim sweep --vehicle``'s options; :class:`SpecError`
    names the first bad option and value. Every surface and speed and both ends of each
    spread are checked on a stop before anything runs."""
    from ewb_vehicle.spec import VehicleSpecError, spec_from_options
    surfaces = _list('--surfaces', args.surfaces)
    speeds = []
    for text in _list('--speeds-kmh', args.speeds_kmh):
        try:
            speeds.append(float(text))
        except ValueError:
            raise _fail('--speeds-kmh', args.speeds_kmh, f'{text!r} is not a number') from None
    if len(set(speeds)) != len(speeds):
        raise _fail('--speeds-kmh', args.speeds_kmh, 'a speed is given twice')
    mu = _spread('--mu-spread', args.mu_spread)
    eta = _spread('--eta-spread', args.eta_spread)
    samples = _whole('--samples', args.samples, 1)
    seed = _whole('--seed', args.seed, 0)
    chunk = _whole('--chunk', args.chunk, 1)
    base = tuple((k, getattr(args, k)) for k in VEHICLE_OPTIONS if getattr(args, k) is not None)
    named = {'--surface': '--surfaces', '--speed-kmh': '--speeds-kmh', '--mu': '--mu-spread',
             '--eta': '--eta-spread'}
    for surface in surfaces:
        for speed in speeds:
            for m, e in zip(mu, eta):     # each bound is checked on its own
                try:
                    spec_from_options({**dict(base), 'surface': surface, 'speed_kmh': speed,
                                       'mu': repr(m), 'eta': repr(e)})
                except VehicleSpecError as exc:
                    text = str(exc)
                    option, _, _ = text.partition('=')
                    if option not in named:
                        raise SpecError(text) from None
                    # Named as the campaign's option, the stop's value in brackets.
                    raise _fail(named[option], _given(args, named[option]),
                                f'{text.partition(": ")[2]} ({text.partition(": ")[0]})'
                                ) from None
    return VehicleSweep(tuple(surfaces), tuple(speeds), mu, eta, samples, seed, base, chunk)


def _given(args: Any, option: str) -> Any:
    return getattr(args, option.lstrip('-').replace('-', '_'))


# -- the stops ----------------------------------------------------------------------------------
def flat_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """A stop's metrics as columns: per-corner figures as ``<name>_<corner>``, the largest
    clamp force over the corners as ``max_clamp_force_N``; the spec left out."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if key == 'spec':
            continue
        if key in _PER_CORNER:
            for c, v in value.items():
                out[_PER_CORNER[key].format(c)] = v
            if key == 'max_clamp_force_N':
                out[key] = max(value.values())
        else:
            out[key] = value
    return out


def run_vehicle_chunk(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Run one chunk of stops (a Dask task): each row's flat metrics.

    Returns ``{'metrics': [dict], 'wall_s': float, 'worker': str or None}``.
    """
    from ewb_vehicle.spec import spec_from_options, vehicle_metrics
    t0 = time.perf_counter()
    metrics = [flat_metrics(vehicle_metrics(spec_from_options(dict(r)))) for r in rows]
    try:
        from distributed import get_worker
        worker = get_worker().address
    except (ImportError, ValueError):
        worker = None
    return {'metrics': metrics, 'wall_s': time.perf_counter() - t0, 'worker': worker}


def vehicle_command(options: Mapping[str, Any], out: str) -> str:
    """The ``ewb-sim vehicle`` command that re-runs the stop of ``options`` exactly: every
    option of its spec written out (:meth:`ewb_vehicle.spec.VehicleSpec.parameters`)."""
    from ewb_vehicle.spec import spec_from_options
    args = ['ewb-sim', 'vehicle']
    for name, text in spec_from_options(dict(options)).parameters().items():
        if text == '':
            continue
        flag = '--' + name.replace('_', '-')
        if name in ('aero', 'rolling'):
            args.append(flag if text == 'true' else f'--no-{name}')
        elif name in ('surface_change', 'fault'):
            for item in text.split(';'):
                args += [flag, item]
        elif name == 'fault_seed' and not options.get('fault'):
            continue
        else:
            args += [flag, text]
    return shlex.join([*args, '--no-plot', '--out', out])


def _write_chunk(path: Path, start: int, options: list[dict[str, Any]], result: dict[str, Any],
                 out: Path) -> None:
    import os

    import pyarrow as pa
    import pyarrow.parquet as pq
    rows = options[start:start + len(result['metrics'])]
    cols: dict[str, Any] = {
        'scenario': pa.array(range(start, start + len(rows)), pa.int64()),
        'surface': pa.array([r['surface'] for r in rows], pa.string()),
        'speed_kmh': pa.array([float(r['speed_kmh']) for r in rows], pa.float64())}
    for name, option in (('pad_mu', 'mu'), ('screw_efficiency', 'eta')):
        values = [dict(item.split('=') for item in r[option].split(',')) for r in rows]
        for c in CORNERS:
            cols[f'{name}_{c}'] = pa.array([float(v[c]) for v in values], pa.float64())
    for key in result['metrics'][0]:
        vals = [m.get(key) for m in result['metrics']]
        cols[key] = (pa.array(vals, pa.bool_()) if key == 'stopped' else
                     pa.array([None if v is None else float(v) for v in vals], pa.float64()))
    cols['command'] = pa.array(
        [vehicle_command(r, str(out / 'rerun' / f'stop_{start + j}'))
         for j, r in enumerate(rows)], pa.string())
    tmp = path.with_suffix('.tmp')
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, path)


def _with_acceptance(table: Any) -> Any:
    """``pass_<metric>`` per criterion (null where it is not judged) and ``pass``: every
    judged criterion met by a car that stopped."""
    import pyarrow as pa
    asphalt = np.array([s.endswith('asphalt') for s in table.column('surface').to_pylist()])
    all_ok = np.array(table.column('stopped').to_pylist(), dtype=bool)
    for c in ACCEPTANCE:
        ok = c.passes(_floats(table, c.metric))
        judged = asphalt if c.metric in ASPHALT_ONLY else np.ones_like(asphalt)
        all_ok &= ok | ~judged
        table = table.append_column(f'pass_{c.metric}', pa.array(
            [bool(o) if j else None for o, j in zip(ok, judged)], pa.bool_()))
    return table.append_column('pass', pa.array(all_ok, pa.bool_()))


def _floats(table: Any, name: str) -> np.ndarray:
    return np.array([math.nan if v is None else float(v)
                     for v in table.column(name).to_pylist()])


def _distribution(c: Criterion | None, values: np.ndarray) -> dict[str, Any]:
    """Median, 5th and 95th percentile and the worst of the finite values; how many null."""
    finite = values[np.isfinite(values)]
    out: dict[str, Any] = {'null': int((~np.isfinite(values)).sum())}
    if not finite.size:
        return {**out, 'median': None, 'p5': None, 'p95': None, 'worst': None}
    p5, median, p95 = np.percentile(finite, [5.0, 50.0, 95.0])
    low_is_bad = c is not None and c.op in ('>=', '>')
    worst = finite.min() if low_is_bad else finite.max()
    return {**out, 'median': float(median), 'p5': float(p5), 'p95': float(p95),
            'worst': float(worst)}


def _pass_rates(table: Any, mask: np.ndarray) -> tuple[float | None, dict[str, float | None]]:
    passed = np.array(table.column('pass').to_pylist(), dtype=bool)[mask]
    per: dict[str, float | None] = {}
    for c in ACCEPTANCE:
        judged = [v for v, m in zip(table.column(f'pass_{c.metric}').to_pylist(), mask)
                  if m and v is not None]
        per[c.metric] = float(np.mean(judged)) if judged else None
    return (float(passed.mean()) if passed.size else None), per


def _summary(table: Any, sweep: VehicleSweep, run: Any) -> dict[str, Any]:
    criteria = {c.metric: c for c in ACCEPTANCE}
    surfaces = table.column('surface').to_pylist()
    speeds = _floats(table, 'speed_kmh')
    cells = []
    for surface, speed in sweep.grid:
        mask = np.array([s == surface for s in surfaces]) & (speeds == speed)
        rate, per = _pass_rates(table, mask)
        cells.append({
            'surface': surface, 'speed_kmh': speed, 'stops': int(mask.sum()),
            'pass_rate': rate, 'pass_rate_per_criterion': per,
            'distribution': {m: _distribution(criteria.get(m), _floats(table, m)[mask])
                             for m in DISTRIBUTION_METRICS}})
    rows = table.to_pylist()
    worst: dict[str, list[dict[str, Any]]] = {}
    for c in ACCEPTANCE:
        judged = np.array([v is not None for v in table.column(f'pass_{c.metric}').to_pylist()])
        bad = np.where(judged, c.badness(_floats(table, c.metric)), -np.inf)
        order = [int(j) for j in np.argsort(-bad, kind='stable')[:WORST_ROWS] if judged[j]]
        worst[c.metric] = [{'row': rows[j], 'command': rows[j]['command']} for j in order]
    rate, per = _pass_rates(table, np.ones(table.num_rows, dtype=bool))
    return {
        'campaign': 'vehicle', 'spec_hash': sweep.digest(),
        'surfaces': list(sweep.surfaces), 'speeds_kmh': list(sweep.speeds_kmh),
        'mu_spread': list(sweep.mu_spread), 'eta_spread': list(sweep.eta_spread),
        'samples': sweep.samples, 'seed': sweep.seed, 'options': dict(sweep.base),
        'scenarios': table.num_rows,
        'passed': int(np.sum(table.column('pass').to_pylist())), 'pass_rate': rate,
        'criteria': {c.metric: c.text + (' (asphalt)' if c.metric in ASPHALT_ONLY else '')
                     for c in ACCEPTANCE},
        'pass_rate_per_criterion': per,
        'cells': cells,
        'not_stopped': int(sum(1 for v in table.column('stopped').to_pylist() if not v)),
        **run.timing(), 'workers_used': list(run.workers_used),
        'worst': worst,
    }


def run_vehicle_sweep(sweep: VehicleSweep, out: Path, scheduler: str | None = None,
                      workers: int | None = None, progress: Progress | None = None,
                      say: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or resume) a vehicle campaign into ``out``; return the summary (also
    ``summary.json``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from ewb_sim.sweep import _json_default
    options = sweep.options()

    def rows(s: int, e: int) -> list[dict[str, Any]]:
        return options[s:e]

    def write(path: Path, start: int, result: dict[str, Any]) -> None:
        _write_chunk(path, start, options, result, out)
    run = run_chunks(out, sweep.digest(), sweep.total, sweep.chunk, rows, run_vehicle_chunk,
                     write, scheduler, workers, progress, say)
    table = pa.concat_tables([pq.read_table(run.root / f'{i:06d}.parquet')
                              for i in range(run.chunks)]).sort_by('scenario')
    table = _with_acceptance(table)
    pq.write_table(table, out / 'results.parquet')
    summary = _summary(table, sweep, run)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=_json_default)
                                      + '\n')
    return summary


def _fmt(v: Any, spec: str = '.3g') -> str:
    return 'null' if v is None else format(v, spec)


def main_vehicle_sweep(args: Any) -> int:
    """``ewb-sim sweep --vehicle`` after argument parsing (the caller maps SpecError to
    exit 2)."""
    sweep = vehicle_sweep_from_args(args)
    out = Path(args.out)
    summary = run_vehicle_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers)
    print(f'ewb-sim sweep --vehicle: {summary["scenarios"]} stops, pass rate '
          f'{100 * summary["pass_rate"]:.1f} % ({summary["computed_scenarios"]} computed, '
          f'{summary["resumed_scenarios"]} resumed, {summary["wall_s"]:.1f} s)')
    for cell in summary['cells']:
        d = cell['distribution']
        print(f'  {cell["surface"]:<16} {cell["speed_kmh"]:6g} km/h  {cell["stops"]:4d} stops  '
              f'pass {100 * cell["pass_rate"]:5.1f} %  distance median '
              f'{_fmt(d["stopping_distance_m"]["median"], ".2f")} m (worst '
              f'{_fmt(d["stopping_distance_m"]["worst"], ".2f")})  mfdd/peak median '
              f'{_fmt(d["mfdd_to_peak"]["median"])} (worst {_fmt(d["mfdd_to_peak"]["worst"])})')
    for metric, entries in summary['worst'].items():
        if entries:
            print(f'  worst {metric}: {entries[0]["command"]}')
    print(f'results: {out / "results.parquet"}')
    print(f'summary: {out / "summary.json"}')
    return 0


# -- the command line ---------------------------------------------------------------------------
def add_vehicle_sweep_arguments(p: Any) -> None:
    """``ewb-sim sweep``'s options of a vehicle campaign (``--vehicle``)."""
    from ewb_sim.vehicle_cli import add_vehicle_arguments
    g = p.add_argument_group(
        'vehicle campaign (--vehicle)', 'stops of the car: surfaces x speeds x samples of '
        "each corner's mu_p and eta_p, drawn uniformly and seeded; the other options are "
        "ewb-sim vehicle's, the same for every stop")
    g.add_argument('--vehicle', action='store_true',
                   help='a vehicle campaign instead of a --spec of the corner')
    g.add_argument('--surfaces', default='dry_asphalt', metavar='S[,S...]',
                   help='road surfaces (each under every wheel) [%(default)s]')
    g.add_argument('--speeds-kmh', default='100', metavar='KMH[,KMH...]',
                   help='initial speeds [%(default)s]')
    g.add_argument('--mu-spread', default='0.3:0.4', metavar='LO:HI',
                   help="each corner's pad friction mu_p, uniform [%(default)s]")
    g.add_argument('--eta-spread', default='0.6:0.7', metavar='LO:HI',
                   help="each corner's screw efficiency eta_p, uniform [%(default)s]")
    g.add_argument('--samples', default='10', metavar='N',
                   help='draws of the four corners, each braked on every surface and speed '
                   '[%(default)s]')
    g.add_argument('--seed', default='0', metavar='S', help='seed [%(default)s]')
    g.add_argument('--chunk', default=str(DEFAULT_CHUNK), metavar='N',
                   help='stops per Dask task [%(default)s]')
    add_vehicle_arguments(g, skip=SWEEP_SKIPS)


def check_sweep_mode(args: Any, parser: Any) -> None:
    """``--spec`` or ``--vehicle``, one of them; a vehicle option without ``--vehicle`` is
    refused by name rather than ignored."""
    if args.vehicle and args.spec is not None:
        raise _fail('--spec', args.spec, 'give --spec (a corner sweep) or --vehicle, not both')
    if args.vehicle:
        return
    if args.spec is None:
        raise SpecError('--spec: missing (a corner sweep), or pass --vehicle (a vehicle '
                        'campaign)')
    for action in parser._actions:
        if action.dest in ('spec', 'out', 'scheduler', 'workers', 'overwrite', 'help'):
            continue
        if getattr(args, action.dest) != action.default:
            raise _fail(action.option_strings[0], getattr(args, action.dest),
                        'is an option of a vehicle campaign: pass --vehicle')
