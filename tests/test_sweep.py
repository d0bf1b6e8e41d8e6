"""``ewb-sim sweep`` on Dask distributed: an embedded cluster, a real
``dask scheduler`` with two ``dask worker`` processes, a worker killed mid-sweep, resume, and
bad specs refused."""

from __future__ import annotations

import io
import json
import math
import shlex
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from ewb_sim.cli import main as ewb_sim_main
from ewb_sim.metrics import METRIC_KEYS, compute_metrics
from ewb_sim.spec import run_spec, validate
from ewb_sim.sweep import Progress, load_sweep_spec, run_chunk, scenario_spec

SPEC = {
    'scenarios': 40,
    'seed': 3,
    'base': {'controller': 'asmc', 'reference': 'modified', 'estimator': 'taylor',
             'duration': 0.4, 'rate': 1000},
    'vary': {'mu': {'uniform': [0.2, 0.6]}, 'eta': {'uniform': [0.585, 0.715]},
             'force': {'choice': [5000, 20000, 30000]}, 'kc': {'normal': [2.0e7, 4.0e5]},
             'encoder_counts_per_rev': {'grid': [0, 1024]}},
    'criteria': {'settling_time_s': '<= 0.25', 'overshoot_pct': '<= 1',
                 'mu_error_final': 'abs <= 0.02'},
    'maps': [['mu', 'encoder_counts_per_rev']],
    'chunk': 5,
}
FLOAT_METRICS = [k for k in METRIC_KEYS if k != 'diverged']


def _write_spec(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _sweep(bin_dir, spec: Path, out: Path, *extra: str, timeout: float = 600):
    return subprocess.run([str(bin_dir / 'ewb-sim'), 'sweep', '--spec', str(spec), '--out',
                           str(out), *extra], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def _table(out: Path) -> dict:
    return pq.read_table(out / 'results.parquet').to_pydict()


def _metrics_equal(a: dict, b: dict, rtol: float = 0.0) -> None:
    assert a['scenario'] == b['scenario']
    for key in FLOAT_METRICS:
        x = np.array([math.nan if v is None else v for v in a[key]], dtype=float)
        y = np.array([math.nan if v is None else v for v in b[key]], dtype=float)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=0, equal_nan=True, err_msg=key)
    assert a['diverged'] == b['diverged'] and a['pass'] == b['pass']


@pytest.fixture(scope='module')
def reference(bin_dir, tmp_path_factory):
    """The spec swept once on an embedded LocalCluster of two workers."""
    root = tmp_path_factory.mktemp('sweep')
    spec = _write_spec(root / 'spec.yaml', SPEC)
    out = root / 'embedded'
    r = _sweep(bin_dir, spec, out, '--workers', '2')
    assert r.returncode == 0, r.stderr
    return spec, out, r


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class DaskCluster:
    """A real ``dask scheduler`` and ``dask worker`` processes on localhost."""

    def __init__(self, bin_dir: Path, workers: int = 2) -> None:
        self.port = _free_port()
        self.address = f'tcp://127.0.0.1:{self.port}'
        dask = str(bin_dir / 'dask')
        self.scheduler = subprocess.Popen(
            [dask, 'scheduler', '--host', '127.0.0.1', '--port', str(self.port),
             '--no-dashboard'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL)
        self.workers = [subprocess.Popen(
            [dask, 'worker', self.address, '--nthreads', '1', '--no-nanny', '--no-dashboard',
             '--name', f'w{i}', '--death-timeout', '60'], stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL) for i in range(workers)]
        self.wait_for_workers(workers)

    def wait_for_workers(self, n: int, timeout: float = 60.0) -> None:
        from distributed import Client
        deadline = time.monotonic() + timeout
        while True:
            try:
                with Client(self.address, timeout='5s') as c:
                    c.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))
                    return
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def close(self) -> None:
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.terminate()
        for p in [*self.workers, self.scheduler]:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=15)
        assert all(p.poll() is not None for p in [*self.workers, self.scheduler])


@pytest.fixture
def cluster(bin_dir):
    c = DaskCluster(bin_dir)
    try:
        yield c
    finally:
        c.close()


def test_embedded_sweep_writes_results_summary_and_maps(reference):
    spec_path, out, run = reference
    spec = load_sweep_spec(str(spec_path))
    t = _table(out)
    assert spec.total == 80 and len(t['scenario']) == 80 and t['scenario'] == list(range(80))
    for key in ('mu', 'eta', 'force', 'kc', 'encoder_counts_per_rev', *METRIC_KEYS, 'error',
                'pass', 'pass_settling_time_s', 'pass_overshoot_pct', 'pass_mu_error_final'):
        assert key in t, key
    assert t['encoder_counts_per_rev'][:4] == [0, 1024, 0, 1024]     # grid crossed
    assert all(e is None for e in t['error'])
    # Every row is the single run of its values; pass is the criteria applied.
    for i in (0, 7, 41, 79):
        values = {**spec.base, **{a.key: t[a.key][i] for a in spec.axes}}
        m = compute_metrics(run_spec(validate(scenario_spec(values))))
        for key in FLOAT_METRICS:
            if m[key] is None:
                assert t[key][i] is None, key
            else:
                assert t[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-9), key
        ok = ((m['settling_time_s'] is not None and m['settling_time_s'] <= 0.25)
              and m['overshoot_pct'] <= 1 and abs(m['mu_error_final']) <= 0.02)
        assert t['pass'][i] == ok
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['scenarios'] == 80 and summary['computed_scenarios'] == 80
    assert summary['pass_rate'] == pytest.approx(np.mean(t['pass']))
    assert 0 < summary['pass_rate'] < 1
    assert set(summary['pass_rate_per_criterion']) == set(SPEC['criteria'])
    assert len(summary['workers_used']) == 2
    maps = summary['maps']
    assert len(maps) == 2 and any('mu_encoder_counts_per_rev' in m for m in maps)
    for m in maps:
        assert Path(m).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'pass rate' in run.stdout and 'worst settling_time_s' in run.stdout


def test_the_worst_rows_rerun_exactly_with_ewb_sim_run(reference, bin_dir, tmp_path):
    _, out, _ = reference
    summary = json.loads((out / 'summary.json').read_text())
    entry = summary['worst']['mu_error_final'][0]
    args = shlex.split(entry['command'])
    assert args[:2] == ['ewb-sim', 'run']
    args[args.index('--out') + 1] = str(tmp_path / 'rerun')
    r = subprocess.run([str(bin_dir / 'ewb-sim'), *args[1:], '--no-plot'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / 'rerun' / 'metrics.json').read_text())
    for key in FLOAT_METRICS:
        row = entry['row'][key]
        if key in ('settling_bound_s', 'settling_to_bound'):
            continue                    # ewb-sim run adds the 12 V bound; a sweep does not
        if m[key] is None:
            assert row is None, key
        else:
            assert row == pytest.approx(m[key], rel=1e-9, abs=1e-9), key


def test_a_real_scheduler_with_two_workers_gives_the_embedded_results(reference, cluster,
                                                                     bin_dir, tmp_path):
    spec, out, _ = reference
    r = _sweep(bin_dir, spec, tmp_path / 'remote', '--scheduler', cluster.address)
    assert r.returncode == 0, r.stderr
    _metrics_equal(_table(tmp_path / 'remote'), _table(out))
    summary = json.loads((tmp_path / 'remote' / 'summary.json').read_text())
    assert len(summary['workers_used']) == 2 and cluster.address in r.stdout


def _chunks(out: Path) -> list[Path]:
    return sorted((out / 'chunks').glob('*/*.parquet'))


def test_a_worker_killed_mid_sweep_still_gives_complete_correct_results(reference, cluster,
                                                                       bin_dir, tmp_path):
    spec, out, _ = reference
    target = tmp_path / 'killed'
    proc = subprocess.Popen([str(bin_dir / 'ewb-sim'), 'sweep', '--spec', str(spec), '--out',
                             str(target), '--scheduler', cluster.address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not _chunks(target) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
        done_at_kill = len(_chunks(target))
        victim = cluster.workers[0]
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert 1 <= done_at_kill < 16, done_at_kill          # killed mid-sweep
    assert proc.returncode == 0, stderr
    _metrics_equal(_table(target), _table(out))
    assert len(_chunks(target)) == 16


def test_a_resumed_sweep_recomputes_nothing_already_done(reference, bin_dir, tmp_path):
    spec, out, _ = reference
    target = tmp_path / 'resume'
    shutil.copytree(out / 'chunks', target / 'chunks')
    chunks = _chunks(target)
    removed = [chunks[3], chunks[10]]
    for c in removed:
        c.unlink()
    kept = {c: (c.stat().st_ino, c.stat().st_mtime_ns) for c in _chunks(target)}
    r = _sweep(bin_dir, spec, target, '--workers', '1')
    assert r.returncode == 0, r.stderr
    summary = json.loads((target / 'summary.json').read_text())
    assert summary['computed_scenarios'] == 10 and summary['resumed_scenarios'] == 70
    assert {c: (c.stat().st_ino, c.stat().st_mtime_ns) for c in kept} == kept
    assert all(c.exists() for c in removed)
    _metrics_equal(_table(target), _table(out))
    # Nothing left to do: nothing is computed (no cluster is even started).
    r = _sweep(bin_dir, spec, target)
    assert r.returncode == 0, r.stderr
    assert json.loads((target / 'summary.json').read_text())['computed_scenarios'] == 0
    assert 'Dask workers' not in r.stdout


def test_an_interrupted_sweep_resumes(reference, cluster, bin_dir, tmp_path):
    spec, out, _ = reference
    target = tmp_path / 'interrupted'
    proc = subprocess.Popen([str(bin_dir / 'ewb-sim'), 'sweep', '--spec', str(spec), '--out',
                             str(target), '--scheduler', cluster.address],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(_chunks(target)) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    done = len(_chunks(target))
    assert 2 <= done < 16
    r = _sweep(bin_dir, spec, target, '--scheduler', cluster.address)
    assert r.returncode == 0, r.stderr
    summary = json.loads((target / 'summary.json').read_text())
    assert summary['resumed_scenarios'] >= 5 * done and summary['computed_scenarios'] > 0
    assert summary['resumed_scenarios'] + summary['computed_scenarios'] == 80
    _metrics_equal(_table(target), _table(out))


def test_run_chunk_names_a_sampled_scenario_outside_the_model():
    rows = [{'mu': 0.35, 'duration': 0.05}, {'mu': 1.0, 'duration': 0.05, 'kc': 1.0e9},
            {'mu': 0.35, 'duration': 0.05, 'force': 1e7}]
    result = run_chunk(rows)
    assert result['error'][0] is None and result['metrics'][0] is not None
    assert 'K_D + K_A' in result['error'][1] and result['metrics'][1] is None
    assert 'force' in result['error'][2]


BAD_SPECS = [
    ({'colour': 'red'}, 'colour: unknown key'),
    ({'vary': {'muu': {'uniform': [0.2, 0.6]}}}, 'vary.muu: unknown key'),
    ({'vary': {'mu': {'uniform': [0.6, 0.2]}}}, 'vary.mu.uniform: empty range'),
    ({'vary': {'mu': {'uniform': [0.3, 0.3]}}}, 'vary.mu.uniform: empty range'),
    ({'scenarios': -5}, 'scenarios: -5'),
    ({'vary': {'eta': {'uniform': [0.6, float('inf')]}}}, 'vary.eta.uniform: bound inf'),
    ({'vary': {'mu': {'normal': [float('nan'), 0.1]}}}, 'vary.mu.normal: bound nan'),
    ({'vary': {'mu': {'normal': [0.3, 0.0]}}}, 'vary.mu.normal: std'),
    ({'vary': {'mu': {'beta': [1, 2]}}}, 'vary.mu.beta: unknown distribution'),
    ({'vary': {'mu': {'choice': []}}}, 'vary.mu.choice: empty list'),
    ({'vary': {'encoder_counts_per_rev': {'grid': [1024, -4096]}}},
     'vary.encoder_counts_per_rev.grid: value -4096'),
    ({'vary': {'encoder_counts_per_rev': {'uniform': [0, 4096]}}},
     'vary.encoder_counts_per_rev.uniform: encoder_counts_per_rev takes discrete values'),
    ({'vary': {'mu': {'uniform': [0.2, 20.0]}}}, 'vary.mu.uniform: value 20.0'),
    ({'criteria': {'settle': '<= 1'}}, 'criteria.settle: unknown metric'),
    ({'criteria': {'overshoot_pct': 'about 1'}}, 'criteria.overshoot_pct:'),
    ({'base': {'force': -3}}, 'base: --force=-3.0'),
    ({'maps': [['mu', 'kc']]}, 'maps:'),
]


@pytest.mark.parametrize('change, message', BAD_SPECS, ids=[m for _, m in BAD_SPECS])
def test_bad_specs_fail_with_one_line_naming_the_key(tmp_path, capsys, change, message):
    doc = {**SPEC, 'vary': {'mu': {'uniform': [0.2, 0.6]}}, 'maps': []}
    for key, value in change.items():
        doc[key] = value
    spec = _write_spec(tmp_path / 'bad.yaml', doc)
    before = spec.read_bytes()
    with pytest.raises(SystemExit) as info:
        ewb_sim_main(['sweep', '--spec', str(spec), '--out', str(tmp_path / 'out')])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert not (tmp_path / 'out').exists() and spec.read_bytes() == before


def test_a_bad_spec_exits_2_from_the_console_script(bin_dir, tmp_path):
    spec = _write_spec(tmp_path / 'bad.yaml', {**SPEC, 'scenarios': 0})
    r = _sweep(bin_dir, spec, tmp_path / 'out')
    assert r.returncode == 2 and 'scenarios: 0' in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and 'Traceback' not in r.stderr


def test_progress_bar_on_a_terminal_shows_done_rate_and_eta():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    stream = Tty()
    bar = Progress(1000, stream)
    bar.t0 -= 2.0
    bar.update(400, 400)
    bar.close()
    text = stream.getvalue()
    assert '400/1000 scenarios' in text and '/s' in text and 'ETA' in text
    quiet = io.StringIO()
    Progress(10, quiet).update(5, 5)
    assert quiet.getvalue() == ''


def test_no_dask_process_is_left_behind(bin_dir):
    c = DaskCluster(bin_dir)
    pids = [p.pid for p in [*c.workers, c.scheduler]]
    c.close()
    port = str(c.port).encode()
    left = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                argv = (entry / 'cmdline').read_bytes()
            except OSError:
                continue
            if b'dask' in argv and port in argv:
                left.append(int(entry.name))
    assert left == [] and all(not Path(f'/proc/{pid}').exists() or
                              (Path(f'/proc/{pid}/stat').read_text().split(')')[-1].split()[0]
                               == 'Z') for pid in pids)
