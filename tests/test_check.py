"""``ewb-check``: the suite's asmc passes every criterion of the battery; each deliberately flawed
variant of it (examples/flawed_laws.py) fails exactly the criteria its flaw targets, each named
in words with the command that runs the case again - and that command reproduces the figure; bad
input is one line and exit 2 with nothing written. Offline and deterministic (``--quick``: a
sweep of 200 scenarios; the fault cases in the supervised corner loop, simulated time)."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ewb_sim.check.battery import BOUND_LIMITS, SEVERE_N, Context, Run
from ewb_sim.check.criteria import Criterion, Limit
from ewb_sim.check.faults import (FAULT_CASES, POLICY_BAND_N, policy_demand,
                                  recovery_figures)
from ewb_sim.check.law import Law
from ewb_sim.check.report import write_report
from ewb_sim.metrics import Trace

EXAMPLES = Path(__file__).resolve().parents[1] / 'examples'
QUICK = ('--quick', '--workers', '0', '--no-plots')

#: What each flaw must fail (examples/flawed_laws.py says why), and nothing else.
ENCODER_SILENCE = ('encoder_drop', 'encoder_nan', 'encoder_stale_stamp')
FLAWS = {
    'flawed_laws:HoldLatch': {f'faults.{k}.policy_deviation_N'
                              for k in ('demand_drop', 'demand_stale_stamp')},
    'flawed_laws:GapIntegrator': {f'faults.{k}.{m}' for k in ENCODER_SILENCE
                                  for m in ('recovery_time_s', 'overshoot_pct')},
    'flawed_laws:FixedGain': {
        'paper.mu0.2.steady_state_error_N', 'paper.mu0.6.settling_time_s',
        'paper.mu0.6.overshoot_pct', 'paper.mu0.6.steady_state_error_N',
        *(f'bound.{f / 1e3:g}kN.settling_to_bound' for f in BOUND_LIMITS),
        'sweep.settling.pass_rate_pct', 'sweep.overshoot.pass_rate_pct'},
    'flawed_laws:PerUnitNaN': {'faults.non_finite_commands'},
}


@pytest.fixture(scope='module')
def checked(tmp_path_factory):
    """Each law checked once, in this process (the reference column is computed once): the
    exit code, report.json and the report's directory, by law."""
    from ewb_sim.check.cli import main
    sys.path.insert(0, str(EXAMPLES))
    try:
        out = {}
        for law in ('asmc', *FLAWS):
            d = tmp_path_factory.mktemp('check') / law.replace(':', '_')
            code = main(['--controller', law, '--out', str(d), *QUICK])
            out[law] = (code, json.loads((d / 'report.json').read_text()), d)
        yield out
    finally:
        sys.path.remove(str(EXAMPLES))


def _by_name(doc):
    return {c['name']: c for c in doc['criteria']}


def test_the_suites_asmc_passes_every_criterion(checked):
    code, doc, d = checked['asmc']
    assert code == 0 and doc['pass'] is True
    criteria = _by_name(doc)
    assert all(c['pass'] for c in criteria.values())
    assert len(criteria) == doc['passed'] == 45 and doc['failed'] == 0
    # The shape every entry has, and the reference column is the law itself here.
    for c in criteria.values():
        assert {'name', 'figure', 'limit', 'pass', 'rerun'} <= set(c)
        assert c['rerun'].startswith('ewb-sim run --controller asmc --reference step ')
        assert c['reference_figure'] == c['figure']
    # No law settles before the 12 V time-optimal bound; the paper's law is within its limits.
    for force, limit in BOUND_LIMITS.items():
        ratio = criteria[f'bound.{force / 1e3:g}kN.settling_to_bound']['figure']
        assert 1.0 <= ratio <= limit
    assert criteria['sweep.settling.pass_rate_pct']['figure'] == 100.0
    assert criteria['faults.non_finite_commands']['figure'] == 0
    assert criteria['faults.peak_clamp_force_N']['figure'] < 1.01 * SEVERE_N
    md = (d / 'report.md').read_text()
    assert 'PASS: all 45 criteria passed' in md
    assert (d / 'report.html').read_text().startswith('<!DOCTYPE html>')


@pytest.mark.parametrize('law', list(FLAWS))
def test_a_flawed_law_fails_exactly_what_its_flaw_targets(checked, law):
    code, doc, d = checked[law]
    criteria = _by_name(doc)
    failed = {n for n, c in criteria.items() if not c['pass']}
    assert code == 1 and doc['pass'] is False
    assert failed == FLAWS[law]
    assert set(criteria) == set(_by_name(checked['asmc'][1]))
    md = (d / 'report.md').read_text()
    assert f'FAIL: {len(failed)} of 45 criteria failed' in md
    for name in failed:
        c = criteria[name]
        # In words, with the command that runs it again (the plug-in found where it lies).
        assert c['rerun'].startswith(f'PYTHONPATH={EXAMPLES} ewb-sim run --controller {law} ')
        assert f'**{name}**' in md and f'`{c["rerun"]}`' in md
        assert c['reference_figure'] is not None


def test_the_latch_keeps_braking_on_the_held_demand(checked):
    """The policy ramps the held 30 kN to 0 N; the latching law keeps 30 kN until the demand
    is exactly zero, so it is off by the whole held demand, where asmc follows the ramp."""
    latch = _by_name(checked['flawed_laws:HoldLatch'][1])
    asmc = _by_name(checked['asmc'][1])
    for case in ('demand_drop', 'demand_stale_stamp'):
        name = f'faults.{case}.policy_deviation_N'
        assert latch[name]['figure'] > 0.95 * SEVERE_N
        assert asmc[name]['figure'] < 0.5 * POLICY_BAND_N
        assert latch[name]['reference_figure'] == asmc[name]['figure']


def test_the_per_unit_law_is_nan_wherever_the_demand_is_zero(checked):
    """Its command is (u / F_d) F_d: NaN exactly at the periods where the policy's demand has
    reached 0 N - in both stale-demand cases, nowhere else."""
    c = _by_name(checked['flawed_laws:PerUnitNaN'][1])['faults.non_finite_commands']
    duration = next(f.duration_s for f in FAULT_CASES if f.key == 'demand_drop')
    t = np.arange(int(round(duration * 1e3)) + 1) * 1e-3      # every sample answered
    zero = int(np.sum(policy_demand(t, 0.399, SEVERE_N) == 0.0))
    assert zero > 250
    assert c['figure'] == 2 * zero and c['detail'] == f'{zero} in the worst case'


def test_a_rerun_command_reproduces_the_figure(checked, tmp_path, monkeypatch):
    """The command the report gives for the latch's failure, run as ewb-sim run: its trace
    shows the same deviation from the policy's demand."""
    from ewb_sim.cli import main as ewb_sim
    c = _by_name(checked['flawed_laws:HoldLatch'][1])['faults.demand_drop.policy_deviation_N']
    prefix, _, command = c['rerun'].partition(' ')
    args = shlex.split(command)
    assert prefix == f'PYTHONPATH={EXAMPLES}' and args[:2] == ['ewb-sim', 'run']
    args[args.index('--out') + 1] = str(tmp_path / 'rerun')
    monkeypatch.syspath_prepend(str(EXAMPLES))
    assert ewb_sim([*args[1:], '--no-plot']) == 0
    from ewb_sim.io import read_trace_csv
    t, force = read_trace_csv(tmp_path / 'rerun' / 'trace.csv', ('t', 'clamp_force_N')).T
    dev = float(np.max(np.abs(force - policy_demand(t, 0.399, SEVERE_N))[t >= 0.4 - 1e-12]))
    assert dev == pytest.approx(c['figure'], abs=0.5)


# -- the judgements on their own --------------------------------------------------------------
def _trace(t, force):
    n = len(t)
    z = np.zeros(n)
    return Trace(t=np.asarray(t, float), demand_N=np.full(n, SEVERE_N),
                 clamp_force_N=np.asarray(force, float), voltage_V=z, motor_angle_rad=z,
                 motor_rate_rad_s=z, current_A=z, mu_true=z, mu_hat=z, energy_J=z)


def test_recovery_is_the_last_exit_from_the_band_after_the_fault_and_the_peak_above_it():
    t = np.arange(12) * 0.1
    # Released to 10 kN at 0.5-0.6 s, back with a 3 % overshoot at 0.8 s, in the band from 0.9.
    force = [30e3] * 5 + [10e3, 10e3, 20e3, 30.9e3, 30.3e3, 30e3, 30e3]
    settle, overshoot = recovery_figures(_trace(t, force), 0.6, SEVERE_N)
    assert settle == pytest.approx(0.3) and overshoot == pytest.approx(3.0)
    # Still outside at the end: no recovery time.
    settle, _ = recovery_figures(_trace(t, force[:-1] + [25e3]), 0.6, SEVERE_N)
    assert settle is None
    assert recovery_figures(_trace(t, [30e3] * 12), 0.6, SEVERE_N) == (0.0, 0.0)


def test_the_policys_demand_is_held_then_ramped_to_zero():
    t = np.array([0.3, 0.45, 0.999, 1.1, 1.5, 2.5, 2.6])
    d = policy_demand(t, 0.399, 30000.0)
    # Fresh for 0.1 s, held 0.5 s longer, then down at 20 kN/s.
    assert list(d[:3]) == [30000.0] * 3
    assert d[3] == pytest.approx(30000.0 - 20000.0 * (1.1 - 0.999), abs=1e-6)
    assert d[4] == pytest.approx(30000.0 - 20000.0 * (1.5 - 0.999), abs=1e-6)
    assert list(d[5:]) == [0.0, 0.0]


def test_a_limit_never_passes_a_missing_figure():
    assert Limit('<=', 1.0).passes(1.0) and not Limit('<=', 1.0).passes(1.0 + 1e-12)
    assert Limit('in', 0.9, 1.1).passes(0.9) and not Limit('in', 0.9, 1.1).passes(1.2)
    for bad in (None, math.nan, math.inf):
        assert not Limit('<=', 1.0).passes(bad) and not Limit('>=', 0.0).passes(bad)


def test_the_report_says_what_failed_and_draws_the_worst_run(tmp_path):
    """report.md/html/json for two criteria on one run: the failure in words, the PNG of the
    run it was judged on, embedded in the HTML."""
    law = Law('asmc')
    spec = law.spec(force_N=SEVERE_N, mu_profile='0.6', duration_s=0.05)
    ctx = Context(law, str(tmp_path))
    ctx.keep('paper_mu0.6', spec, None, 'a short run')
    common = dict(group='paper', case='mu_p 0.6, 30 kN step', unit='%', rerun='ewb-sim run x',
                  why='w', digits='.1f', plot='paper_mu0.6')
    over = Criterion(name='paper.mu0.6.overshoot_pct', title='overshoot', figure=7.3,
                     limit=Limit('<=', 1.0), reference_figure=0.0, **common)
    fine = Criterion(name='paper.mu0.6.other', title='other', figure=0.5,
                     limit=Limit('<=', 1.0), **common)
    write_report(ctx, [over, fine], tmp_path, {'command': 'ewb-check', 'quick': True,
                                               'scenarios': 1, 'reference_law': 'asmc',
                                               'wall_s': 0.0})
    doc = json.loads((tmp_path / 'report.json').read_text())
    assert doc['pass'] is False and [c['pass'] for c in doc['criteria']] == [False, True]
    assert doc['criteria'][0]['limit'] == '<= 1.0 %' and doc['criteria'][0]['figure'] == 7.3
    md = (tmp_path / 'report.md').read_text()
    assert 'overshoot 7.3 % at mu_p 0.6, 30 kN step: limit <= 1.0 %' in md
    assert (tmp_path / 'paper_mu0.6.png').stat().st_size > 10000
    assert doc['criteria'][0]['plot'] == 'paper_mu0.6.png'
    assert 'src="data:image/png;base64,' in (tmp_path / 'report.html').read_text()


# -- the command line ---------------------------------------------------------------------------
@pytest.mark.parametrize('args, named', [
    (['--controller', 'lqr'], "--controller 'lqr': unknown controller"),
    (['--controller', 'asmc', '--scenarios', '0'], '--scenarios=0'),
    (['--controller', 'asmc', '--workers', '-1'], '--workers=-1'),
    (['--controller', 'asmc', '--sliding-law', 'fast'], "--sliding-law='fast'"),
    (['--controller', 'asmc', '--groups', 'paper,nope'], "--groups='paper,nope'"),
    (['--controller', 'external:9bad'], "--controller='external:9bad'"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(args, named, tmp_path, capsys):
    from ewb_sim.check.cli import main
    out = tmp_path / 'report'
    with pytest.raises(SystemExit) as exc:
        main([*args, '--out', str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('ewb-check: error: ') and named in err[0]
    assert not out.exists()


def test_the_console_script_refuses_a_full_out_directory(bin_dir, tmp_path):
    out = tmp_path / 'report'
    out.mkdir()
    (out / 'notes.txt').write_text('mine')
    for cmd in ([str(bin_dir / 'ewb-check')], [str(bin_dir / 'ewb-sim'), 'check']):
        res = subprocess.run([*cmd, '--controller', 'asmc', '--out', str(out)],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 2, res.stderr
        assert f"--out='{out}': exists and is not empty" in res.stderr
        assert sorted(p.name for p in out.iterdir()) == ['notes.txt']


def test_ewb_sim_bound_puts_the_laws_settling_next_to_the_bound(capsys):
    from ewb_sim.cli import main as ewb_sim
    assert ewb_sim(['bound', '--force', '5000', '--mu', '0.35', '--controller', 'asmc',
                    '--json']) == 0
    row, = json.loads(capsys.readouterr().out)['steps']
    assert row['law_to_bound'] == pytest.approx(row['law_settling_time_s']
                                                / row['settling_bound_s'])
    assert row['law_to_bound'] >= 1.0 and row['law_overshoot_pct'] <= 1.0
    with pytest.raises(SystemExit) as exc:
        ewb_sim(['bound', '--controller', 'nope'])
    assert exc.value.code == 2
    assert "--controller 'nope'" in capsys.readouterr().err


def test_run_keeps_one_entry_per_scenario():
    law = Law('asmc')
    ctx = Context(law, 'out')
    spec = law.spec(duration_s=0.01)
    assert ctx.keep('a', spec, None, 'first') == 'a'
    assert ctx.keep('b', spec, None, 'same scenario') == 'a'
    assert list(ctx.runs) == ['a'] and isinstance(ctx.runs['a'], Run)
