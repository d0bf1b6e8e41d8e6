"""``ewb-sim sweep``: robustness campaigns of many scenarios on Dask distributed.

A sweep spec (YAML) names a base scenario, the axes to vary and the pass criteria::

    scenarios: 10000          # samples of the random axes (ignored for a pure grid)
    seed: 1
    base: {controller: asmc, reference: modified, estimator: taylor, force: 30000,
           duration: 1.0, rate: 1000}
    vary:                     # a run option or a parameter-file key
      mu:  {uniform: [0.2, 0.6]}
      eta: {uniform: [0.585, 0.715]}
      force: {choice: [5000, 20000, 30000]}
      caliper_stiffness_N_m: {normal: [2.0e7, 2.0e6]}
      encoder_counts_per_rev: {grid: [0, 4096, 1024]}   # grid axes are crossed with samples
    criteria: {settling_time_s: "<= 0.25", overshoot_pct: "<= 1",
               mu_error_final: "abs <= 0.02"}
    maps: [[mu, kc]]          # optional: robustness maps of these pairs too
    chunk: 500                # optional: scenarios per task

Run options are those of ``ewb-sim run`` (:data:`RUN_OPTIONS`); every other key is a key of the
parameter file (``ewb_plant/config/ewb_nominal.yaml``, the actuator effects included). Samples
are drawn with numpy's PCG64 from ``seed``, axis by axis in the order written; scenario
``i * G + g`` is sample i crossed with grid point g (G grid points).

The scenarios are cut into chunks; each chunk is one task on a Dask worker that runs its
scenarios batched (:mod:`ewb_sim.batch`) where the law is array-native (``asmc``, ``smc``, a
plug-in that declares ``array_native = True``) and one by one otherwise (``pi``, ``full-smc``,
any other plug-in, an open-loop voltage profile). The workers are an embedded ``LocalCluster``
by default, or those of any running scheduler (``--scheduler tcp://HOST:8786``: ``dask
scheduler`` and ``dask worker`` on several hosts, dask-jobqueue, dask-kubernetes). The
scheduler re-runs the chunk of a worker that dies. Each finished chunk is written to
``DIR/chunks/<spec hash>/`` as it arrives, so a re-run of the same spec computes only the
chunks that are missing.

Output: ``DIR/results.parquet`` (one row per scenario: ``scenario``, each varied value, every
key of metrics.json, ``error`` (why a sampled scenario is not simulable, else null), ``pass``
and ``pass_<metric>`` per criterion), ``DIR/summary.json`` (pass rates, worst cases with their
rows and the ``ewb-sim run`` command that re-runs each exactly) and ``DIR/map_*.png``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from ewb_plant.friction import ConstantMu
from ewb_plant.params import EFFECT_KEYS, EWBParams, ParameterError, check_pad_mu
from ewb_sim.metrics import METRIC_KEYS
from ewb_sim.spec import RunSpec, SpecError, validate

__all__ = ['SweepSpec', 'load_sweep_spec', 'parse_sweep_spec', 'run_sweep', 'RUN_OPTIONS',
           'scenario_spec', 'rerun_command', 'command_for_spec', 'run_chunk']

#: Run options a sweep may set or vary, and the RunSpec field each sets.
RUN_OPTIONS = {
    'controller': 'controller', 'reference': 'reference', 'estimator': 'estimator',
    'force': 'force_N', 'mu': 'mu_profile', 'mu_profile': 'mu_profile', 'eta': 'eta',
    'duration': 'duration_s', 'rate': 'rate_hz', 'params': 'params_path',
    'supply_limit': 'supply_limit_V', 'kc': 'plant_caliper_stiffness_N_m',
    'demand': 'demand', 'sliding_law': 'sliding_law',
}
_STRING_OPTIONS = ('controller', 'reference', 'estimator', 'params', 'mu_profile', 'demand',
                   'sliding_law')
_PARAM_KEYS = tuple(f.name for f in dataclasses.fields(EWBParams))
_INT_KEYS = {f.name for f in dataclasses.fields(EWBParams) if f.metadata.get('kind') is int}
_BOOL_KEYS = {f.name for f in dataclasses.fields(EWBParams) if f.metadata.get('kind') is bool}
_DISTRIBUTIONS = ('uniform', 'normal', 'choice', 'grid')
_TOP_KEYS = ('scenarios', 'seed', 'base', 'vary', 'criteria', 'maps', 'chunk')
_CRITERION = re.compile(r'^\s*(abs\s+)?(<=|>=|<|>|==)\s*(\S+)\s*$')
DEFAULT_CHUNK = 500
#: Worst cases listed per criterion in summary.json.
WORST_ROWS = 5


@dataclasses.dataclass(frozen=True)
class Axis:
    key: str
    kind: str                 #: uniform, normal, choice or grid
    values: tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class Criterion:
    metric: str
    absolute: bool
    op: str
    threshold: float
    text: str

    def passes(self, values: np.ndarray) -> np.ndarray:
        """Boolean per value (NaN, a metric that is null, fails)."""
        v = np.abs(values) if self.absolute else values
        with np.errstate(invalid='ignore'):
            ok = {'<=': v <= self.threshold, '<': v < self.threshold,
                  '>=': v >= self.threshold, '>': v > self.threshold,
                  '==': v == self.threshold}[self.op]
        return ok & np.isfinite(v)

    def badness(self, values: np.ndarray) -> np.ndarray:
        """Larger is worse (null: worst of all), for ranking the worst cases."""
        v = np.abs(values) if self.absolute else values
        if self.op in ('<=', '<'):
            bad = v - self.threshold
        elif self.op in ('>=', '>'):
            bad = self.threshold - v
        else:
            bad = np.abs(v - self.threshold)
        return np.where(np.isfinite(bad), bad, np.inf)


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    scenarios: int
    seed: int
    base: dict[str, Any]
    axes: tuple[Axis, ...]
    criteria: tuple[Criterion, ...]
    maps: tuple[tuple[str, str], ...]
    chunk: int
    source: str = '<spec>'

    @property
    def random_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.kind != 'grid')

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.kind == 'grid')

    @property
    def grid_size(self) -> int:
        return math.prod(len(a.values) for a in self.grid_axes)

    @property
    def samples(self) -> int:
        return self.scenarios if self.random_axes or not self.grid_axes else 1

    @property
    def total(self) -> int:
        return self.samples * self.grid_size

    def digest(self) -> str:
        """Hash of everything that decides the rows (resume key)."""
        doc = {'scenarios': self.samples, 'seed': self.seed, 'base': self.base,
               'vary': [[a.key, a.kind, list(a.values)] for a in self.axes],
               'chunk': self.chunk}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()
                              ).hexdigest()[:16]

    def values(self) -> dict[str, list[Any]]:
        """Every scenario's varied values, column by column (scenario i * G + g)."""
        rng = np.random.default_rng(self.seed)
        drawn: dict[str, np.ndarray | list[Any]] = {}
        n = self.samples
        for a in self.axes:
            if a.kind == 'uniform':
                drawn[a.key] = rng.uniform(a.values[0], a.values[1], n)
            elif a.kind == 'normal':
                drawn[a.key] = rng.normal(a.values[0], a.values[1], n)
            elif a.kind == 'choice':
                drawn[a.key] = [a.values[i] for i in rng.integers(0, len(a.values), n)]
        grid = list(itertools.product(*(a.values for a in self.grid_axes)))
        cols: dict[str, list[Any]] = {a.key: [] for a in self.axes}
        for i in range(n):
            for point in grid:
                for a in self.random_axes:
                    v = drawn[a.key][i]
                    cols[a.key].append(v.item() if isinstance(v, np.generic) else v)
                for a, v in zip(self.grid_axes, point):
                    cols[a.key].append(v)
        return cols


class SweepSpecError(SpecError):
    """A sweep spec is invalid; the message names the key."""


def _fail(where: str, msg: str) -> SweepSpecError:
    return SweepSpecError(f'{where}: {msg}')


def _number(where: str, v: Any) -> float:
    if isinstance(v, str):
        try:
            v = float(v)         # YAML 1.1 reads 2.0e7 as a string
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(where, f'{v!r} is not a number')
    if not math.isfinite(v):
        raise _fail(where, f'bound {v!r} is not finite')
    return float(v)


def _coerce(key: str, where: str, v: Any) -> Any:
    """A value for ``key`` as the RunSpec or the parameter file takes it."""
    if key in _BOOL_KEYS:
        if not isinstance(v, bool):
            raise _fail(where, f'{v!r}: {key} takes true or false')
        return v
    if key in _INT_KEYS:
        f = _number(where, v)
        if f != int(f):
            raise _fail(where, f'{v!r}: {key} takes whole numbers')
        return int(f)
    if key in _STRING_OPTIONS:
        if not isinstance(v, str):
            raise _fail(where, f'{v!r}: {key} takes a string')
        return v
    if key in EFFECT_KEYS and key in ('caliper_stiffness_table', 'supply_emf_profile'):
        return v
    return _number(where, v)


def _check_key(key: Any, where: str) -> str:
    if not isinstance(key, str) or (key not in RUN_OPTIONS and key not in _PARAM_KEYS):
        raise _fail(f'{where}.{key}', 'unknown key (expected a run option: '
                    f'{", ".join(RUN_OPTIONS)}, or a parameter-file key)')
    return key


def _axis(key: str, entry: Any) -> Axis:
    where = f'vary.{key}'
    if not isinstance(entry, dict) or len(entry) != 1:
        raise _fail(where, f'expected one of {{{", ".join(k + ": ..." for k in _DISTRIBUTIONS)}}}')
    (kind, arg), = entry.items()
    if kind not in _DISTRIBUTIONS:
        raise _fail(f'{where}.{kind}', f'unknown distribution (expected one of '
                    f'{", ".join(_DISTRIBUTIONS)})')
    where = f'{where}.{kind}'
    if not isinstance(arg, list):
        raise _fail(where, f'{arg!r}: expected a list')
    if kind in ('uniform', 'normal'):
        if key in _INT_KEYS or key in _BOOL_KEYS or key in _STRING_OPTIONS:
            raise _fail(where, f'{key} takes discrete values: use choice or grid')
        if len(arg) != 2:
            shape = 'low, high' if kind == 'uniform' else 'mean, std'
            raise _fail(where, f'{arg!r}: expected [{shape}]')
        a, b = (_number(where, v) for v in arg)
        if kind == 'uniform' and not a < b:
            raise _fail(where, f'empty range [{a!r}, {b!r}] (needs low < high)')
        if kind == 'normal' and not b > 0:
            raise _fail(where, f'std {b!r} must be > 0')
        return Axis(key, kind, (a, b))
    if not arg:
        raise _fail(where, 'empty list')
    return Axis(key, kind, tuple(_coerce(key, where, v) for v in arg))


def _criterion(metric: Any, text: Any) -> Criterion:
    where = f'criteria.{metric}'
    if metric not in METRIC_KEYS or metric == 'diverged':
        raise _fail(where, f'unknown metric (expected one of '
                    f'{", ".join(k for k in METRIC_KEYS if k != "diverged")})')
    m = _CRITERION.match(str(text))
    if not m:
        raise _fail(where, f'{text!r}: expected e.g. "<= 0.25" or "abs <= 0.02"')
    return Criterion(metric, bool(m.group(1)), m.group(2), _number(where, m.group(3)),
                     str(text).strip())


def parse_sweep_spec(doc: Any, source: str = '<spec>') -> SweepSpec:
    """Validate a sweep spec document; :class:`SweepSpecError` names the first bad key."""
    if not isinstance(doc, dict):
        raise _fail(source, 'expected a mapping with base, vary, criteria')
    for k in doc:
        if k not in _TOP_KEYS:
            raise _fail(str(k), f'unknown key (expected {", ".join(_TOP_KEYS)})')
    scenarios = doc.get('scenarios', 1)
    if isinstance(scenarios, bool) or not isinstance(scenarios, int) or scenarios < 1:
        raise _fail('scenarios', f'{scenarios!r}: must be a whole number >= 1')
    seed = doc.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail('seed', f'{seed!r}: must be a whole number >= 0')
    chunk = doc.get('chunk', DEFAULT_CHUNK)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise _fail('chunk', f'{chunk!r}: must be a whole number >= 1')
    base_doc = doc.get('base') or {}
    if not isinstance(base_doc, dict):
        raise _fail('base', 'expected a mapping of run options and parameter-file keys')
    base = {_check_key(k, 'base'): _coerce(k, f'base.{k}', v) for k, v in base_doc.items()}
    vary_doc = doc.get('vary') or {}
    if not isinstance(vary_doc, dict):
        raise _fail('vary', 'expected a mapping of key: {distribution: [...]}')
    axes = tuple(_axis(_check_key(k, 'vary'), v) for k, v in vary_doc.items())
    keys = [a.key for a in axes]
    if 'mu' in keys + list(base) and 'mu_profile' in keys + list(base):
        raise _fail('vary.mu_profile', 'give mu or mu_profile, not both')
    crit_doc = doc.get('criteria') or {}
    if not isinstance(crit_doc, dict):
        raise _fail('criteria', 'expected a mapping of metric: "<op> value"')
    criteria = tuple(_criterion(k, v) for k, v in crit_doc.items())
    maps_doc = doc.get('maps') or []
    if not isinstance(maps_doc, list):
        raise _fail('maps', 'expected a list of [axis, axis] pairs')
    maps = []
    for pair in maps_doc:
        if (not isinstance(pair, list) or len(pair) != 2 or pair[0] == pair[1]
                or any(p not in keys for p in pair)):
            raise _fail('maps', f'{pair!r}: expected a pair of two varied keys')
        maps.append((pair[0], pair[1]))
    spec = SweepSpec(scenarios, seed, base, axes, criteria, tuple(maps), chunk, source)
    _check_values(spec)
    return spec


def load_sweep_spec(path: str) -> SweepSpec:
    """Read and validate a sweep spec file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise _fail('--spec', f'{path!r}: cannot read: {exc.strerror}') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise _fail('--spec', f'{path!r}: not valid YAML: {exc}'.replace('\n', ' ')) from None
    return parse_sweep_spec(doc, path)


# -- scenarios ----------------------------------------------------------------------------------
def scenario_spec(values: dict[str, Any]) -> RunSpec:
    """The RunSpec of one scenario from its run options and parameter-file keys."""
    fields: dict[str, Any] = {}
    overrides = []
    for key, v in values.items():
        if key in RUN_OPTIONS:
            if key == 'mu':
                v = repr(float(v))
            fields[RUN_OPTIONS[key]] = v
        else:
            overrides.append((key, _hashable(v)))
    return RunSpec(**fields, param_overrides=tuple(sorted(overrides)))


def _hashable(v: Any) -> Any:
    return tuple(_hashable(x) for x in v) if isinstance(v, (list, tuple)) else v


def _check_values(spec: SweepSpec) -> None:
    """Validate the base and each axis's extreme values on it (one line naming the key)."""
    try:
        validate(scenario_spec(spec.base))
    except SpecError as exc:
        raise _fail('base', str(exc)) from None
    for a in spec.axes:
        if a.kind == 'uniform':
            probes = list(a.values)
        elif a.kind == 'normal':
            probes = [a.values[0] + k * a.values[1] for k in (-3, 0, 3)]
        else:
            probes = list(a.values)
        for v in probes:
            try:
                validate(scenario_spec({**spec.base, a.key: v}))
            except SpecError as exc:
                raise _fail(f'vary.{a.key}.{a.kind}', f'value {v!r}: {exc}') from None


def _scenario_error(run: RunSpec, cache: Any) -> str | None:
    """Why a sampled scenario cannot be simulated (a combination out of the model's domain)."""
    try:
        design = cache.design(run)
        plant = cache.plant(run)
        if not (0 < run.force_N <= design.max_clamp_force_N):
            return f'force={run.force_N!r}: must lie in (0, max_clamp_force_N]'
        if not 0 < run.eta <= 1:
            return f'eta={run.eta!r}: must lie in (0, 1]'
        profile = run.friction()
        times = [0.0] if isinstance(profile, ConstantMu) else np.linspace(0, run.duration_s, 201)
        for t in times:
            check_pad_mu(plant, profile(float(t)), 'pad_mu')
    except (ParameterError, ValueError) as exc:
        return str(exc)
    return None


def run_chunk(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Run one chunk (a Dask task): each row's metrics, batched where the law is array-native
    and one run each otherwise; the invalid ones named.

    Returns ``{'metrics': [dict or None], 'error': [str or None], 'wall_s': float}``.
    """
    from ewb_sim.batch import _ParamsCache, run_metrics
    t0 = time.perf_counter()
    cache = _ParamsCache()
    runs = [scenario_spec(r) for r in rows]
    errors = [_scenario_error(r, cache) for r in runs]
    ok = [i for i, e in enumerate(errors) if e is None]
    metrics: list[dict[str, Any] | None] = [None] * len(rows)
    for i, m in zip(ok, run_metrics([runs[i] for i in ok])):
        metrics[i] = m
    try:
        from distributed import get_worker
        worker = get_worker().address
    except (ImportError, ValueError):
        worker = None
    return {'metrics': metrics, 'error': errors, 'wall_s': time.perf_counter() - t0,
            'worker': worker}


def rerun_command(values: dict[str, Any], out: str) -> str:
    """The ``ewb-sim run`` command that re-runs one scenario exactly."""
    return command_for_spec(scenario_spec(values), out)


def command_for_spec(run: RunSpec, out: str) -> str:
    """The ``ewb-sim run`` command of a scenario, its fault schedule included."""
    d = RunSpec()
    args = ['ewb-sim', 'run', '--controller', run.controller, '--reference', run.reference,
            '--estimator', run.estimator]
    if run.demand is None:
        args += ['--force', repr(float(run.force_N))]
    else:
        args += ['--demand', run.demand]
    try:
        args += ['--mu', repr(float(run.mu_profile))]
    except ValueError:
        args += ['--mu-profile', run.mu_profile]
    args += ['--eta', repr(float(run.eta)), '--duration', repr(float(run.duration_s)),
             '--rate', repr(float(run.rate_hz))]
    if run.params_path != d.params_path:
        args += ['--params', str(run.params_path)]
    if run.supply_limit_V is not None:
        args += ['--supply-limit', repr(float(run.supply_limit_V))]
    if run.plant_caliper_stiffness_N_m is not None:
        args += ['--kc', repr(float(run.plant_caliper_stiffness_N_m))]
    if run.sliding_law != d.sliding_law:
        args += ['--sliding-law', run.sliding_law]
    for key, v in run.param_overrides:
        text = json.dumps(v) if isinstance(v, (bool, list, tuple)) else repr(v)
        args += ['--set', f'{key}={text}']
    for fault in run.faults:
        args += ['--fault', fault]
    if run.fault_seed != d.fault_seed:
        args += ['--fault-seed', str(run.fault_seed)]
    return shlex.join([*args, '--out', out])


# -- running ------------------------------------------------------------------------------------
class Progress:
    """A one-line progress bar on a terminal (scenarios done, rate, ETA); quiet otherwise."""

    def __init__(self, total: int, stream: Any = None) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.t0 = time.monotonic()
        self.done = 0
        self.fresh = 0

    def update(self, done: int, fresh: int) -> None:
        self.done, self.fresh = done, fresh
        if not self.tty:
            return
        elapsed = time.monotonic() - self.t0
        rate = fresh / elapsed if elapsed > 0 else 0.0
        left = self.total - done
        eta = f'{left / rate:5.0f} s' if rate > 0 else '    ? s'
        width = 30
        filled = int(width * done / max(self.total, 1))
        self.stream.write(f'\r[{"#" * filled}{"." * (width - filled)}] {done}/{self.total} '
                          f'scenarios  {rate:7.0f}/s  ETA {eta}')
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


def _chunk_path(root: Path, index: int) -> Path:
    return root / f'{index:06d}.parquet'


def _write_chunk(path: Path, spec: SweepSpec, start: int, values: dict[str, list[Any]],
                 result: dict[str, Any]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    n = len(result['metrics'])
    cols: dict[str, Any] = {'scenario': pa.array(range(start, start + n), pa.int64())}
    for a in spec.axes:
        cols[a.key] = _arrow_column(values[a.key][start:start + n])
    for key in METRIC_KEYS:
        vals = [None if m is None else m.get(key) for m in result['metrics']]
        cols[key] = (pa.array(vals, pa.bool_()) if key == 'diverged'
                     else pa.array([None if v is None else float(v) for v in vals],
                                   pa.float64()))
    cols['error'] = pa.array(result['error'], pa.string())
    table = pa.table(cols)
    tmp = path.with_suffix('.tmp')
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _arrow_column(vals: list[Any]) -> Any:
    import pyarrow as pa
    if all(isinstance(v, bool) for v in vals):
        return pa.array(vals, pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pa.array(vals, pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.array([float(v) for v in vals], pa.float64())
    return pa.array([v if isinstance(v, str) else json.dumps(v) for v in vals], pa.string())


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Callable[[], None]]:
    from distributed import Client, LocalCluster
    if scheduler:
        client = Client(scheduler, timeout='20s')
        return client, client.close
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, dashboard_address=None)
    client = Client(cluster)

    def close() -> None:
        client.close()
        cluster.close()
    return client, close


@dataclasses.dataclass(frozen=True)
class ChunkedRun:
    """What :func:`run_chunks` did: where the chunks are and how much it computed."""

    root: Path
    chunks: int
    fresh: int
    resumed: int
    wall_s: float
    compute_s: float
    workers_used: tuple[str, ...]

    def timing(self) -> dict[str, Any]:
        """summary.json's figures of the run (scenarios computed and resumed, seconds)."""
        return {'computed_scenarios': self.fresh, 'resumed_scenarios': self.resumed,
                'wall_s': self.wall_s,
                'scenarios_per_s': self.fresh / self.wall_s if self.wall_s > 0 and self.fresh
                else None,
                'worker_compute_s': self.compute_s}


def run_chunks(out: Path, digest: str, total: int, chunk: int,
               rows: Callable[[int, int], list[Any]], task: Callable[[list[Any]], dict[str, Any]],
               write: Callable[[Path, int, dict[str, Any]], None], scheduler: str | None,
               workers: int | None, progress: Progress | None,
               say: Callable[[str], None]) -> ChunkedRun:
    """Run the chunks of a campaign that are not yet in ``out/chunks/<digest>/`` on Dask.

    ``rows(start, end)`` gives a chunk's inputs, ``task`` (run on a worker) its result, and
    ``write(path, start, result)`` stores it as it arrives: a chunk on disk is never computed
    again, so a campaign interrupted anywhere resumes.
    """
    from distributed import as_completed
    out.mkdir(parents=True, exist_ok=True)
    root = out / 'chunks' / digest
    root.mkdir(parents=True, exist_ok=True)
    bounds = [(s, min(s + chunk, total)) for s in range(0, total, chunk)]
    done = [i for i in range(len(bounds)) if _chunk_path(root, i).exists()]
    todo = [i for i in range(len(bounds)) if i not in set(done)]
    resumed = sum(bounds[i][1] - bounds[i][0] for i in done)
    progress = progress or Progress(total)
    progress.update(resumed, 0)
    t0 = time.monotonic()
    fresh = 0
    compute_s = 0.0
    used: set[str] = set()
    if todo:
        client, close = _client(scheduler, workers)
        try:
            nworkers = len(client.scheduler_info().get('workers', {}))
            say(f'ewb-sim sweep: {total} scenarios in {len(bounds)} chunks '
                f'({len(done)} already done), {nworkers} Dask workers at '
                f'{client.scheduler.address}')
            futures = {}
            for i in todo:
                s, e = bounds[i]
                fut = client.submit(task, rows(s, e), pure=False, key=f'ewb-chunk-{digest}-{i}')
                futures[fut] = i
            for fut in as_completed(futures):
                i = futures[fut]
                result = fut.result()
                s, e = bounds[i]
                write(_chunk_path(root, i), s, result)
                fresh += e - s
                compute_s += result['wall_s']
                if result.get('worker'):
                    used.add(result['worker'])
                progress.update(resumed + fresh, fresh)
        finally:
            progress.close()
            close()
    else:
        progress.close()
    return ChunkedRun(root, len(bounds), fresh, resumed, time.monotonic() - t0, compute_s,
                      tuple(sorted(used)))


def run_sweep(spec: SweepSpec, out: Path, scheduler: str | None = None,
              workers: int | None = None, progress: Progress | None = None,
              say: Callable[[str], None] = print, maps: bool = True) -> dict[str, Any]:
    """Run (or resume) a sweep into ``out``; return the summary (also ``summary.json``).
    ``maps``: also draw the robustness maps (``map_*.png``)."""
    values = spec.values()

    def rows(s: int, e: int) -> list[dict[str, Any]]:
        return [{**spec.base, **{a.key: values[a.key][j] for a in spec.axes}}
                for j in range(s, e)]

    def write(path: Path, start: int, result: dict[str, Any]) -> None:
        _write_chunk(path, spec, start, values, result)
    run = run_chunks(out, spec.digest(), spec.total, spec.chunk, rows, run_chunk, write,
                     scheduler, workers, progress, say)
    table = _collect(run.root, run.chunks)
    table = _with_criteria(table, spec)
    import pyarrow.parquet as pq
    pq.write_table(table, out / 'results.parquet')
    summary = _summary(table, spec, out, run)
    summary['workers_used'] = list(run.workers_used)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=_json_default)
                                      + '\n')
    summary['maps'] = write_maps(table, spec, out) if maps else []
    summary['influence'] = axis_influence(table, spec)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=_json_default)
                                      + '\n')
    return summary


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(repr(v))


def _collect(root: Path, chunks: int) -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq
    tables = [pq.read_table(_chunk_path(root, i)) for i in range(chunks)]
    return pa.concat_tables(tables).sort_by('scenario')


def _with_criteria(table: Any, spec: SweepSpec) -> Any:
    import pyarrow as pa
    all_ok = np.ones(table.num_rows, dtype=bool)
    errors = np.array([e is not None for e in table.column('error').to_pylist()], dtype=bool)
    for c in spec.criteria:
        v = _floats(table, c.metric)
        ok = c.passes(v) & ~errors
        table = table.append_column(f'pass_{c.metric}', pa.array(ok, pa.bool_()))
        all_ok &= ok
    return table.append_column('pass', pa.array(all_ok & ~errors, pa.bool_()))


def _floats(table: Any, name: str) -> np.ndarray:
    return np.array([math.nan if v is None else float(v)
                     for v in table.column(name).to_pylist()])


def _summary(table: Any, spec: SweepSpec, out: Path, run: ChunkedRun) -> dict[str, Any]:
    n = table.num_rows
    passed = np.array(table.column('pass').to_pylist(), dtype=bool)
    errors = [e for e in table.column('error').to_pylist() if e is not None]
    rows = table.to_pylist()
    worst: dict[str, list[dict[str, Any]]] = {}
    # Ties (a null metric: never settled) are broken by how far from the demand the run
    # ended, so the worst listed are the furthest off.
    force = _floats(table, 'force') if 'force' in table.column_names else np.full(
        n, float(scenario_spec(spec.base).force_N))
    off = np.abs(_floats(table, 'steady_state_error_N')) / np.maximum(np.abs(force), 1.0)
    off = np.where(np.isfinite(off), off, np.inf)
    for c in spec.criteria:
        bad = c.badness(_floats(table, c.metric))
        order = np.lexsort((-off, -bad))[:WORST_ROWS]
        entries = []
        for j in order:
            row = rows[int(j)]
            vals = {**spec.base, **{a.key: row[a.key] for a in spec.axes}}
            for a in spec.axes:
                if a.key in ('caliper_stiffness_table', 'supply_emf_profile') and isinstance(
                        vals[a.key], str):
                    vals[a.key] = json.loads(vals[a.key])
            entries.append({'row': row, 'command': rerun_command(
                vals, str(out / 'rerun' / f'scenario_{row["scenario"]}'))})
        worst[c.metric] = entries
    return {
        'spec': spec.source, 'spec_hash': spec.digest(), 'scenarios': n,
        'passed': int(passed.sum()), 'pass_rate': float(passed.mean()) if n else math.nan,
        'criteria': {c.metric: c.text for c in spec.criteria},
        'pass_rate_per_criterion': {
            c.metric: float(np.mean(table.column(f'pass_{c.metric}').to_pylist()))
            for c in spec.criteria},
        'invalid_scenarios': len(errors),
        'diverged': int(sum(1 for v in table.column('diverged').to_pylist() if v)),
        **run.timing(),
        'worst': worst,
    }


# -- robustness maps ----------------------------------------------------------------------------
_MAX_DISCRETE = 12
_BINS = 10


def _bins(values: list[Any]) -> tuple[np.ndarray, list[str]]:
    """Cell index per value and the cells' labels: each value if few, else 10 equal bins."""
    uniq = sorted(set(values), key=lambda v: (isinstance(v, str), v))
    if len(uniq) <= _MAX_DISCRETE or not all(isinstance(v, (int, float)) for v in uniq):
        index = {v: i for i, v in enumerate(uniq)}
        labels = [f'{v:.4g}' if isinstance(v, (int, float)) else str(v) for v in uniq]
        return np.array([index[v] for v in values]), labels
    x = np.asarray(values, dtype=float)
    # Equal bins over the central 99 % (a normal axis's tails go to the end bins).
    lo, hi = np.quantile(x, [0.005, 0.995])
    if not hi > lo:
        lo, hi = x.min(), x.max()
    edges = np.linspace(lo, hi, _BINS + 1)
    idx = np.clip(np.searchsorted(edges, x, side='right') - 1, 0, _BINS - 1)
    return idx, [f'{0.5 * (a + b):.4g}' for a, b in zip(edges[:-1], edges[1:])]


def _score(table: Any, spec: SweepSpec) -> np.ndarray:
    passed = np.array(table.column('pass').to_pylist(), dtype=float)
    if spec.criteria and 0 < passed.mean() < 1:
        return passed
    if spec.criteria:
        bad = spec.criteria[0].badness(_floats(table, spec.criteria[0].metric))
        finite = bad[np.isfinite(bad)]
        return np.where(np.isfinite(bad), bad, finite.max() if finite.size else 0.0)
    return passed


def axis_influence(table: Any, spec: SweepSpec) -> dict[str, float]:
    """Share of the variance of pass/fail each axis explains on its own (correlation ratio
    eta^2 over the axis's cells), largest first."""
    y = _score(table, spec)
    out = {}
    total = float(np.sum((y - y.mean()) ** 2))
    for a in spec.axes:
        idx, _ = _bins(table.column(a.key).to_pylist())
        between = sum(float((idx == b).sum()) * (float(y[idx == b].mean()) - y.mean()) ** 2
                      for b in np.unique(idx))
        out[a.key] = between / total if total > 0 else 0.0
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _worst(c: Criterion, v: np.ndarray) -> float:
    if not v.size:
        return math.nan
    if not np.all(np.isfinite(v)):
        return math.inf
    v = np.abs(v) if c.absolute else v
    return float(v.min() if c.op in ('>=', '>') else v.max())


#: How a map shows a cell that no scenario fell in, and one whose metric is null.
EMPTY_CELL: dict[str, Any] = {'facecolor': 'white', 'edgecolor': '0.55', 'hatch': '////'}
NULL_CELL_COLOR = '0.25'
EMPTY_LABEL = 'no scenario in this cell'
NULL_LABEL = 'null metric (never settled, diverged or not finite)'


def write_maps(table: Any, spec: SweepSpec, out: Path) -> list[str]:
    """Robustness maps (PNG): pass rate and the worst value of each criterion's metric per
    cell, over the two most influential axes and each pair the spec names."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    if not spec.axes or table.num_rows == 0:
        return []
    ranked = list(axis_influence(table, spec))
    pairs: list[tuple[str, ...]] = [tuple(ranked[:2])]
    for named in spec.maps:
        if named not in pairs and named[::-1] not in pairs:
            pairs.append(named)
    paths = []
    for pair in pairs:
        fig = map_figure(table, spec, pair)
        path = out / f'map_{"_".join(pair)}.png'
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(str(path))
    return paths


def map_figure(table: Any, spec: SweepSpec, pair: Sequence[str]) -> Any:
    """One robustness map over ``pair`` (one axis: a single row of cells) as a Figure.

    A cell no scenario fell in is hatched white (:data:`EMPTY_CELL`); a cell whose worst
    metric is null - a scenario that never settled - is dark grey (:data:`NULL_CELL_COLOR`)
    with "null" in it; the legend says which is which.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Rectangle
    passed = np.array(table.column('pass').to_pylist(), dtype=bool)
    metrics = {c.metric: _floats(table, c.metric) for c in spec.criteria}
    xi, xl = _bins(table.column(pair[0]).to_pylist())
    if len(pair) > 1:
        yi, yl = _bins(table.column(pair[1]).to_pylist())
    else:
        yi, yl = np.zeros(table.num_rows, dtype=int), ['all']
    counts = np.zeros((len(yl), len(xl)), dtype=int)
    np.add.at(counts, (yi, xi), 1)
    panels = 1 + len(spec.criteria)
    fig, axes = plt.subplots(1, panels, figsize=(4.2 * panels + 0.6, 4.6), squeeze=False)
    for p, ax in enumerate(axes[0]):
        grid = np.full((len(yl), len(xl)), math.nan)
        for (j, i), n in np.ndenumerate(counts):
            if not n:
                continue
            cell = (xi == i) & (yi == j)
            if p == 0:
                grid[j, i] = 100.0 * passed[cell].mean()
            else:
                c = spec.criteria[p - 1]
                grid[j, i] = _worst(c, metrics[c.metric][cell])
        if p == 0:
            im = ax.imshow(grid, origin='lower', cmap='RdYlGn', vmin=0, vmax=100,
                           aspect='auto')
            ax.set_title('pass rate, %')
            fmt = '{:.0f}'
        else:
            c = spec.criteria[p - 1]
            shown = np.where(np.isinf(grid), np.nan, grid)
            finite = shown[np.isfinite(shown)]
            lo = float(min(finite.min(), c.threshold)) if finite.size else 0.0
            hi = float(max(finite.max(), c.threshold)) if finite.size else 1.0
            cmap = plt.get_cmap('RdYlGn' if c.op in ('>=', '>') else 'RdYlGn_r'
                                ).with_extremes(bad=NULL_CELL_COLOR)
            im = ax.imshow(shown, origin='lower', cmap=cmap, vmin=lo, vmax=hi,
                           aspect='auto')
            ax.set_title(f'worst {"|" if c.absolute else ""}{c.metric}'
                         f'{"|" if c.absolute else ""}\n(pass: {c.text})', fontsize=9)
            fmt = '{:.3g}'
        # Over the image: a cell without scenarios is no null result and must not look like one.
        for (j, i), n in np.ndenumerate(counts):
            if not n:
                ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, lw=0, **EMPTY_CELL))
        if len(xl) * len(yl) <= 150:
            for (j, i), v in np.ndenumerate(grid):
                if math.isnan(v):
                    continue
                text = 'null' if math.isinf(v) else fmt.format(v)
                ax.text(i, j, text, ha='center', va='center', fontsize=6,
                        color='white' if math.isinf(v) else 'black')
        ax.set_xticks(range(len(xl)), xl, rotation=60, fontsize=7)
        ax.set_yticks(range(len(yl)), yl, fontsize=7)
        ax.set_xlabel(pair[0])
        if len(pair) > 1:
            ax.set_ylabel(pair[1])
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    n = table.num_rows
    fig.suptitle(f'{spec.source}: {n} scenarios, {100 * passed.mean():.1f} % pass', fontsize=10)
    handles = [Patch(label=EMPTY_LABEL, **EMPTY_CELL)]
    if spec.criteria:
        handles.append(Patch(facecolor=NULL_CELL_COLOR, edgecolor='none', label=NULL_LABEL))
    fig.legend(handles=handles, loc='lower center', ncol=len(handles), fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def main_sweep(args: Any) -> int:
    """``ewb-sim sweep`` after argument parsing (the caller maps SpecError to exit 2)."""
    spec = load_sweep_spec(args.spec)
    if args.workers is not None and args.workers < 1:
        raise _fail('--workers', f'{args.workers!r}: must be >= 1')
    out = Path(args.out)
    summary = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers)
    print(f'ewb-sim sweep: {summary["scenarios"]} scenarios, pass rate '
          f'{100 * summary["pass_rate"]:.1f} % ({summary["computed_scenarios"]} computed, '
          f'{summary["resumed_scenarios"]} resumed, {summary["wall_s"]:.1f} s)')
    for metric, rate in summary['pass_rate_per_criterion'].items():
        print(f'  {metric:<22} {spec_criterion(spec, metric):<12} {100 * rate:6.1f} % pass')
    for metric, entries in summary['worst'].items():
        if entries:
            print(f'  worst {metric}: {entries[0]["command"]}')
    print(f'results: {out / "results.parquet"}')
    print(f'summary: {out / "summary.json"}')
    for path in summary.get('maps', []):
        print(f'map: {path}')
    return 0


def spec_criterion(spec: SweepSpec, metric: str) -> str:
    return next(c.text for c in spec.criteria if c.metric == metric)
