"""Laws as plug-ins: ``--controller package.module:Class`` and names registered under the entry
points ``ewb.controllers``, through the factory every tool uses - the example law run, swept
(batched and looped) and swept in frequency from a module outside the repository, and from an
installed entry point; the suite's fallbacks for what a law leaves out; refusals that name the
value."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from ewb_controller.asmc import ReducedSMC
from ewb_controller.base import Measurement
from ewb_controller.factory import (BUILTIN_CONTROLLERS, ControllerError, check_controller,
                                    controller_is_array_native, controller_names,
                                    make_controller)
from ewb_plant.model import reduced_coefficients
from ewb_plant.simulator import EWBSimulator
from ewb_sim.batch import BatchUnsupported, check_batchable, run_metrics, simulate_batch
from ewb_sim.io import read_trace_csv
from ewb_sim.metrics import METRIC_KEYS, compute_metrics
from ewb_sim.runner import Scenario, constant_demand, simulate
from ewb_sim.spec import RunSpec, run_spec, validate
from ewb_sim.sweep import scenario_spec

EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'my_law.py'
FLOAT_METRICS = [k for k in METRIC_KEYS if k != 'diverged']

#: Beside the example (byo_pd.py): the same law declared not array-native, a law with only the
#: required members, and laws of the wrong shape.
MODULES = {
    'byo_pd_looped': """
        from byo_pd import AnglePD


        class LoopedPD(AnglePD):
            array_native = False
        """,
    'byo_bare': """
        import math

        from ewb_controller.base import NEEDS_ENCODER, ControlOutput


        class Bare:
            name = 'bare'
            needs = frozenset({NEEDS_ENCODER})

            def __init__(self, params, period_s):
                self.seen = []

            def reset(self):
                self.seen = []

            def update(self, t_s, measurement, demand_N):
                self.seen.append(measurement)
                return ControlOutput(1.5, False, 0.35, math.nan, 0.0, 0.0, math.nan)


        class Holding(Bare):
            def hold_voltage(self, measurement):
                return -2.5
        """,
    'byo_raises': """
        import nonexistent_dependency_of_a_law
        """,
    'byo_syntax': """
        def update(:
        """,
    'byo_shapes': """
        from byo_bare import Bare


        class NoUpdate:
            name, needs = 'no-update', frozenset({'encoder'})

            def __init__(self, params, period_s):
                pass

            def reset(self):
                pass


        class OneArg(Bare):
            def __init__(self, params):
                pass


        class BadUpdate(Bare):
            def update(self, t_s):
                pass


        class BadNeeds(Bare):
            needs = frozenset({'lidar'})


        class NoName(Bare):
            name = None


        class Refuses(Bare):
            def __init__(self, params, period_s):
                raise ValueError('no such caliper')


        def make_law(params, period_s):
            return Bare(params, period_s)
        """,
}

#: A value, and what its refusal says after ``'<value>': ``.
REFUSALS = [
    ('lqr', 'unknown controller: expected one of asmc, smc, full-smc, pi'),
    ('byo_absent:Law', "module 'byo_absent' does not import: ModuleNotFoundError: No module "
                       "named 'byo_absent'"),
    ('byo_raises:Law', "module 'byo_raises' does not import: ModuleNotFoundError: No module "
                       "named 'nonexistent_dependency_of_a_law'"),
    ('byo_syntax:Law', "module 'byo_syntax' does not import: SyntaxError"),
    ('byo_pd:Nope', "module 'byo_pd' has no class 'Nope'"),
    ('byo_pd:', 'expected package.module:Class'),
    ('byo_shapes:make_law', 'make_law is a function, not a class'),
    ('byo_shapes:NoUpdate', 'class NoUpdate has no update() (a law has update(t_s, '
                            'measurement, demand_N), reset(), needs, name)'),
    ('byo_shapes:OneArg', 'class OneArg: the constructor takes (params), not (params, '
                          'period_s)'),
    ('byo_shapes:BadUpdate', 'class BadUpdate: update takes (self, t_s), not (self, t_s, '
                             'measurement, demand_N)'),
    ('byo_shapes:BadNeeds', "BadNeeds.needs=frozenset({'lidar'}): must be a frozenset of "
                            'ewb_controller.base.NEEDS_* (clamp_force, encoder, full_state)'),
    ('byo_shapes:NoName', 'NoName.name=None: must be a non-empty string'),
    ('byo_shapes:Refuses', 'Refuses(params, period_s) raised ValueError: no such caliper'),
]


@pytest.fixture(scope='module')
def plugin_dir(tmp_path_factory) -> Path:
    """The example law as ``byo_pd`` in a temporary directory outside the repository, with the
    modules above beside it."""
    root = tmp_path_factory.mktemp('plugins')
    shutil.copy(EXAMPLE, root / 'byo_pd.py')
    for name, source in MODULES.items():
        (root / f'{name}.py').write_text(textwrap.dedent(source).lstrip())
    return root


@pytest.fixture(scope='module')
def site_dir(tmp_path_factory) -> Path:
    """An 'installed' distribution: the example law as ``byo_ep_pd`` and a dist-info whose
    entry points register it as ``angle-pd-ep``, a name whose module is missing, and a name
    that a built-in has."""
    root = tmp_path_factory.mktemp('site')
    shutil.copy(EXAMPLE, root / 'byo_ep_pd.py')
    info = root / 'byo_ep_pd-0.1.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text('Metadata-Version: 2.1\nName: byo-ep-pd\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text(
        '[ewb.controllers]\nangle-pd-ep = byo_ep_pd:AnglePD\nghost = byo_ghost:Law\n'
        'asmc = byo_ep_pd:AnglePD\n')
    return root


@pytest.fixture
def on_path(plugin_dir, monkeypatch):
    monkeypatch.syspath_prepend(str(plugin_dir))
    return plugin_dir


def ewb_sim(bin_dir: Path, path: Path, *args: str, timeout: float = 600):
    env = {**os.environ, 'PYTHONPATH': str(path)}
    return subprocess.run([str(bin_dir / 'ewb-sim'), *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL, env=env)


def _close(a, b, scale: float = 1.0, rtol: float = 1e-12) -> bool:
    """Equal to ``rtol`` of the larger of |b| and ``scale`` (what a near-zero value is taken
    relative to: the demand for a force)."""
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= rtol * max(abs(b), scale)


def _scale(key: str, force_N: float) -> float:
    return force_N if key.endswith('_N') else 1.0


# -- ewb-sim run ---------------------------------------------------------------------------------
def test_the_example_law_runs_in_ewb_sim_run_from_a_module_outside_the_repository(
        plugin_dir, bin_dir, tmp_path, params, on_path, report):
    out = tmp_path / 'pd'
    r = ewb_sim(bin_dir, plugin_dir, 'run', '--controller', 'byo_pd:AnglePD', '--force', '20000',
                '--mu', '0.35', '--duration', '0.4', '--out', str(out), '--no-plot')
    assert r.returncode == 0, r.stderr
    assert 'scenario: byo_pd:AnglePD,' in r.stdout
    m = json.loads((out / 'metrics.json').read_text())
    # At mu_c the PD settles within 1.1x the 12 V bound; it has no adaptation, so nothing else.
    assert m['settling_time_s'] is not None and m['settling_to_bound'] <= 1.1
    assert abs(m['steady_state_error_N']) < 1.0 and m['max_abs_voltage_V'] == 12.0
    # The trace is the law's own, stepped here directly against the same plant.
    from byo_pd import AnglePD
    direct = simulate(EWBSimulator(params, 0.35, 0.65), AnglePD(params, 1e-3),
                      constant_demand(20000.0), Scenario(0.4, 1000.0))
    assert np.array_equal(read_trace_csv(out / 'trace.csv'), direct.columns(), equal_nan=True)
    report(f'plug-in byo_pd:AnglePD, 20 kN at mu_c: settling {m["settling_time_s"]:.3f} s '
           f'({m["settling_to_bound"]:.3f}x the 12 V bound), overshoot '
           f'{m["overshoot_pct"]:.2f} %')


def test_the_example_law_through_the_nodes_equals_its_offline_run(plugin_dir, ewb_run,
                                                                   ewb_offline):
    """The same module outside the repository, found through PYTHONPATH, run by the controller
    node (``-p controller:=byo_pd:AnglePD``, which ewb-bringup passes) in lockstep over DDS:
    every step equal to ``ewb-sim run`` with the same options."""
    from ewb_testing import assert_same_run
    env = {**os.environ, 'PYTHONPATH': str(plugin_dir)}
    args = ('--controller', 'byo_pd:AnglePD', '--force', '20000', '--mu', '0.3',
            '--duration', '0.3')
    ros = ewb_run(*args, env=env).check()
    off = ewb_offline(*args, env=env).check()
    assert_same_run(ros, off)
    assert ros.metrics['settling_time_s'] == pytest.approx(off.metrics['settling_time_s'],
                                                           rel=1e-9)
    assert 'byo_pd:AnglePD' in ros.stdout


def test_the_controller_node_refuses_a_bad_plugin_in_one_line(plugin_dir, bin_dir):
    """A law that cannot be loaded: the node names the value and why, exit 2, before any
    topic is created."""
    env = {**os.environ, 'PYTHONPATH': str(plugin_dir)}
    for value, why in (('byo_pd:Nope', "has no class 'Nope'"),
                       ('byo_raises:Law', 'nonexistent_dependency_of_a_law')):
        r = subprocess.run([str(bin_dir / 'ewb-controller'), '--ros-args', '-p',
                            f'controller:={value}'], capture_output=True, text=True,
                           timeout=60, stdin=subprocess.DEVNULL, env=env)
        assert r.returncode == 2, (value, r.stdout + r.stderr)
        assert value in r.stderr and why in r.stderr, r.stderr
        assert 'Traceback' not in r.stderr


def test_the_example_law_misses_the_force_off_mu_c_having_no_adaptation(on_path):
    """The example law has no adaptation: off mu_c it misses the force by the model error
    (the reason for the paper's law), and the suite reports it as it is."""
    errors = {mu: compute_metrics(run_spec(validate(RunSpec(
        controller='byo_pd:AnglePD', force_N=20000.0, mu_profile=repr(mu),
        duration_s=0.5))))['steady_state_error_N'] for mu in (0.2, 0.35, 0.6)}
    assert errors[0.2] < -400.0 and errors[0.6] > 400.0 and abs(errors[0.35]) < 1.0


# -- ewb-sim sweep: batched when array-native, looped otherwise ----------------------------------
SWEEP = {
    'scenarios': 1000, 'seed': 5,
    'base': {'controller': 'byo_pd:AnglePD', 'duration': 0.3, 'rate': 1000},
    'vary': {'mu': {'uniform': [0.2, 0.5]}, 'eta': {'uniform': [0.585, 0.715]},
             'force': {'choice': [10000, 20000, 30000]}},
    'criteria': {'settling_time_s': '<= 0.2'},
    'chunk': 500,
}


def _sweep(bin_dir, path, tmp_path, doc, name):
    spec = tmp_path / f'{name}.yaml'
    spec.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / name
    r = ewb_sim(bin_dir, path, 'sweep', '--spec', str(spec), '--out', str(out), '--workers', '1')
    assert r.returncode == 0, r.stderr
    return pq.read_table(out / 'results.parquet').to_pydict(), json.loads(
        (out / 'summary.json').read_text())


def test_the_example_law_sweeps_1000_scenarios_batched_as_its_single_runs(
        plugin_dir, bin_dir, tmp_path, on_path, report):
    assert controller_is_array_native('byo_pd:AnglePD')
    table, summary = _sweep(bin_dir, plugin_dir, tmp_path, SWEEP, 'batched')
    assert table['scenario'] == list(range(1000)) and set(table['error']) == {None}
    # Near mu_c every step settles in time; far from it the force misses the 2 % band.
    mu = np.array(table['mu'])
    passed = np.array(table['pass'])
    assert passed[np.abs(mu - 0.35) < 0.05].all()
    assert not passed[np.abs(mu - 0.35) > 0.13].any()
    # Any row is its single run, to rounding.
    for i in np.random.default_rng(0).choice(1000, 6, replace=False):
        values = {**SWEEP['base'], **{k: table[k][i] for k in SWEEP['vary']}}
        single = compute_metrics(run_spec(validate(scenario_spec(values))))
        for key in FLOAT_METRICS:
            assert _close(table[key][i], single[key], _scale(key, values['force'])), (
                i, key, table[key][i], single[key])
    report(f'plug-in sweep of 1000 scenarios, batched: pass rate {summary["pass_rate"]:.3f} '
           f'(settling <= 0.2 s, mu_p 0.2-0.5), {summary["wall_s"]:.1f} s on one worker')


def test_a_law_that_is_not_array_native_sweeps_looped_with_the_same_rows(
        plugin_dir, bin_dir, tmp_path, on_path):
    small = {**SWEEP, 'scenarios': 40, 'chunk': 20}
    looped_doc = {**small, 'base': {**small['base'], 'controller': 'byo_pd_looped:LoopedPD'}}
    with pytest.raises(BatchUnsupported, match="controller='byo_pd_looped:LoopedPD': not "
                       'array-native'):
        check_batchable(validate(RunSpec(controller='byo_pd_looped:LoopedPD')))
    batched, _ = _sweep(bin_dir, plugin_dir, tmp_path, small, 'batched40')
    looped, _ = _sweep(bin_dir, plugin_dir, tmp_path, looped_doc, 'looped40')
    assert looped['scenario'] == batched['scenario'] == list(range(40))
    for key in FLOAT_METRICS:
        for a, b, force in zip(looped[key], batched[key], batched['force']):
            assert _close(b, a, _scale(key, force)), (key, a, b)
    assert looped['pass'] == batched['pass']


def test_batched_plugin_equals_its_single_runs_with_effects(on_path, report):
    """The array-native plug-in in the batch, under the actuator effects and varied designs:
    each scenario as its single run to 1e-12; run_metrics takes the looped route for the
    variant that is not array-native and gives the same numbers."""
    rng = np.random.default_rng(2)
    specs = [validate(RunSpec(
        controller='byo_pd:AnglePD', force_N=float(rng.choice([5000.0, 20000.0])),
        mu_profile=repr(float(rng.uniform(0.25, 0.45))), eta=float(rng.uniform(0.6, 0.7)),
        duration_s=0.2, demand=['abs:20000,0.6,10,0.05', None][i % 2],
        param_overrides=tuple(sorted({
            'caliper_stiffness_N_m': float(rng.uniform(1.8e7, 2.2e7)),
            'encoder_counts_per_rev': 1024, 'supply_emf_V': 11.0,
            'supply_resistance_ohm': 0.02}.items())))) for i in range(12)]
    res = simulate_batch(specs, record=True)
    worst = 0.0
    for spec, trace in zip(specs, res.traces):
        a, b = trace.columns(), run_spec(spec).columns()
        scale = np.max(np.abs(b), axis=0)
        scale[scale == 0] = 1.0
        worst = max(worst, float(np.nanmax(np.abs(a - b) / scale)))
    assert worst <= 1e-12
    looped = run_metrics([dataclasses.replace(spec, controller='byo_pd_looped:LoopedPD')
                          for spec in specs])
    for spec, m_batched, m_looped in zip(specs, res.metrics, looped):
        for key in FLOAT_METRICS:
            assert _close(m_batched[key], m_looped[key], _scale(key, spec.force_N)), key
    report(f'plug-in batched vs single runs (12, effects on): trace {worst:.1e} (relative)')


# -- ewb-sim bode ---------------------------------------------------------------------------------
def test_ewb_sim_bode_takes_a_plugin(plugin_dir, bin_dir, tmp_path):
    out = tmp_path / 'bode'
    r = ewb_sim(bin_dir, plugin_dir, 'bode', '--controller', 'byo_pd:AnglePD', '--freqs', '2,40',
                '--mu', '0.35', '--out', str(out))
    assert r.returncode == 0, r.stderr
    (curve,) = json.loads((out / 'bode.json').read_text())['curves']
    assert curve['law'] == 'byo_pd:AnglePD'
    slow, fast = curve['rows']
    assert abs(slow['amplitude_ratio'] - 1.0) < 0.05 and fast['amplitude_ratio'] < 0.9


# -- an entry point -------------------------------------------------------------------------------
def test_a_law_registered_as_an_entry_point_runs_by_its_name(plugin_dir, site_dir, bin_dir,
                                                             tmp_path):
    r = ewb_sim(bin_dir, site_dir, 'run', '--help')
    assert 'angle-pd-ep' in ''.join(r.stdout.split())       # wrapped at hyphens, maybe
    out = {}
    for name, path, value in (('ep', site_dir, 'angle-pd-ep'),
                              ('module', plugin_dir, 'byo_pd:AnglePD')):
        out[name] = tmp_path / name
        r = ewb_sim(bin_dir, path, 'run', '--controller', value, '--force', '10000', '--mu',
                    '0.3', '--duration', '0.2', '--out', str(out[name]), '--no-plot')
        assert r.returncode == 0, r.stderr
    assert np.array_equal(read_trace_csv(out['ep'] / 'trace.csv'),
                          read_trace_csv(out['module'] / 'trace.csv'), equal_nan=True)


def test_entry_points_are_listed_checked_and_never_replace_a_built_in(site_dir, params,
                                                                      monkeypatch):
    monkeypatch.syspath_prepend(str(site_dir))
    names = controller_names()
    assert names[:4] == BUILTIN_CONTROLLERS and names.count('asmc') == 1
    assert {'angle-pd-ep', 'ghost'} <= set(names[4:])
    assert make_controller('angle-pd-ep', params).name == 'angle-pd'
    assert isinstance(make_controller('asmc', params), ReducedSMC)
    with pytest.raises(ControllerError) as err:
        check_controller('ghost')
    assert str(err.value) == ("'ghost': entry point ewb.controllers:ghost = byo_ghost:Law: "
                              "module 'byo_ghost' does not import: ModuleNotFoundError: No "
                              "module named 'byo_ghost'")


# -- what a law may leave out --------------------------------------------------------------------
def test_a_law_without_the_optional_members_gets_the_suites_fallbacks(on_path, params):
    law = make_controller('byo_bare:Bare', params, period_s=1e-3)
    assert (law.name, law.needs, law.config) == ('bare', frozenset({'encoder'}), None)
    out = law.update(0.0, Measurement(0.0, 0.0), 1000.0)
    assert out.voltage_V == 1.5 and len(law.seen) == 1         # the law's own, and its state
    law.reset()
    assert law.seen == []
    assert law.reconfigure(object()) is law                    # settings fixed for the run
    # Holding: the design model's equilibrium q(mu_c) theta / r, saturated at the supply.
    c = reduced_coefficients(params, params.pad_mu_nominal)
    assert law.hold_voltage(Measurement(64.8, 0.0)) == pytest.approx(c.q * 64.8 / c.r,
                                                                     rel=1e-15)
    assert law.hold_voltage(Measurement(64.8, 0.0)) == pytest.approx(0.4105, abs=1e-4)
    assert law.hold_voltage(Measurement(1.0e4, 0.0)) == 12.0
    assert law.hold_voltage(Measurement(-1.0e4, 0.0, supply_voltage_V=9.0)) == -9.0
    # A law's own hold_voltage is used where it has one.
    assert make_controller('byo_bare:Holding', params).hold_voltage(Measurement(1.0, 0.0)) \
        == -2.5


def test_the_runner_gives_a_plugin_what_it_needs_only(on_path, params):
    law = make_controller('byo_bare:Bare', params)
    simulate(EWBSimulator(params, 0.35), law, constant_demand(1000.0), Scenario(0.005, 1000.0))
    assert len(law.seen) == 5
    assert all(math.isnan(m.clamp_force_N) and m.full_state is None for m in law.seen)


# -- refusals -------------------------------------------------------------------------------------
@pytest.mark.parametrize('value, reason', REFUSALS)
def test_a_value_that_names_no_usable_law_is_refused_naming_it(on_path, value, reason):
    with pytest.raises(ControllerError) as err:
        check_controller(value)
    assert str(err.value).startswith(f'{value!r}: {reason}'), str(err.value)
    assert '\n' not in str(err.value)


@pytest.mark.parametrize('value, reason', [REFUSALS[i] for i in (0, 2, 4, 7, 8, 10)])
def test_the_command_line_exits_2_with_one_line_and_writes_nothing(plugin_dir, bin_dir,
                                                                   tmp_path, value, reason):
    out = tmp_path / 'never'
    r = ewb_sim(bin_dir, plugin_dir, 'run', '--controller', value, '--out', str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"ewb-sim: error: --controller '{value}': {reason}"), r.stderr
    assert not out.exists()


def test_sweep_and_bode_refuse_a_bad_controller_by_name(plugin_dir, bin_dir, tmp_path):
    spec = tmp_path / 'bad.yaml'
    spec.write_text(yaml.safe_dump({**SWEEP, 'base': {'controller': 'byo_pd:Nope'}}))
    r = ewb_sim(bin_dir, plugin_dir, 'sweep', '--spec', str(spec), '--out', str(tmp_path / 's'))
    assert r.returncode == 2 and "--controller 'byo_pd:Nope': module 'byo_pd' has no class " \
        "'Nope'" in r.stderr, r.stderr
    r = ewb_sim(bin_dir, plugin_dir, 'bode', '--controller', 'lqr', '--out', str(tmp_path / 'b'))
    assert r.returncode == 2 and "--controller 'lqr': unknown controller" in r.stderr
    assert not (tmp_path / 's').exists() and not (tmp_path / 'b').exists()
