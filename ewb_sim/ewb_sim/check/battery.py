"""The battery ``ewb-check`` scores a law on: the paper's scenarios, tracking against the 12 V
bound and modulated demands, the robustness sweep, and (:mod:`ewb_sim.check.faults`) the
controller-side faults. docs/conformance.md gives every criterion with its limit and why.

Each group returns its criteria and leaves the runs they were judged on in the context
(:class:`Context`), by key, so that the report can plot the worst run of each criterion and the
suite's asmc can be scored on the very same cases (:func:`reference_figures`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ewb_sim.bode import run_duration_s
from ewb_sim.bound import MAX_OVERSHOOT, law_against_bound
from ewb_sim.check.criteria import Criterion, Limit
from ewb_sim.check.law import REFERENCE_LAW, Law
from ewb_sim.metrics import Trace, compute_metrics
from ewb_sim.spec import RunSpec

__all__ = ['Context', 'Run', 'run_battery', 'simulate', 'reference_figures', 'keep_reference',
           'PAPER_MU',
           'SEVERE_N', 'MAX_FORCE_N', 'BOUND_LIMITS', 'SWEEP_SCENARIOS', 'QUICK_SCENARIOS',
           'sweep_doc', 'GROUPS']

#: The paper's severe braking (section 6) at its three pad frictions; mu_c = 0.35.
SEVERE_N = 30000.0
PAPER_MU = (0.2, 0.35, 0.6)
PAPER_DURATION_S = 1.0
#: The paper's target settling time is 0.2-0.25 s (section 6): the upper end.
SETTLING_S = 0.25
#: The overshoot the suite holds its laws to (the 12 V bound assumes it), %.
OVERSHOOT_PCT = 100.0 * MAX_OVERSHOOT
#: |steady-state error| (mean over the last 5 % of the run), 0.5 % of the severe demand.
STEADY_ERROR_N = 150.0
#: A law may spend twice the energy of the paper's law on a case, and never less than this, J.
ENERGY_FACTOR = 2.0
ENERGY_FLOOR_J = 20.0
#: No case may exceed the parameter file's max_clamp_force_N.
MAX_FORCE_N = 60000.0

#: Steps against the 12 V time-optimal bound, and the ratio each may reach: the paper's law
#: (asmc, step reference) plus ~10 %. Its linear surface is a first-order lag of 1/lambda =
#: 12.5 ms that a small step cannot hide behind the supply limit (2.07x at 5 kN, 1.09x at 30 kN;
#: the time-optimal sliding law is at 1.00-1.04x).
BOUND_LIMITS = {5000.0: 2.25, 10000.0: 1.65, 20000.0: 1.30, 30000.0: 1.20}
BOUND_DURATION_S = 0.5

#: The ABS-like pattern (``abs:PEAK,DEPTH,HZ``) and the RMS tracking error it may leave, N:
#: 12 % of its peak (the paper's law leaves 9 %, the time-optimal one 7 %: the motor's speed
#: limits the release whatever the law does).
ABS_DEMAND = 'abs:10000,0.7,4'
ABS_DURATION_S = 1.2
ABS_RMS_N = 1200.0
#: The sine of the frequency response and the band its amplitude ratio must stay in.
BODE_MEAN_N, BODE_AMPLITUDE_N, BODE_HZ = 15000.0, 3000.0, 5.0
BODE_BAND = (0.90, 1.10)
#: Where tracking and the faults are judged: the design pad friction mu_c.
NOMINAL_MU = 0.35

#: Scenarios of the robustness sweep; ``--quick`` runs this many fewer.
SWEEP_SCENARIOS = 2000
QUICK_SCENARIOS = 200
SWEEP_SEED = 2031
#: The sweep's axes: the paper's pad friction, screw efficiency +-10 %, and the caliper
#: stiffness within an end-of-line calibration of +-1 % (an encoder-only law turns the motor
#: angle into force with its design K_C: an error in it is a force error of the same share).
SWEEP_AXES = {'mu': {'uniform': [0.2, 0.6]}, 'eta': {'uniform': [0.585, 0.715]},
              'kc': {'uniform': [1.98e7, 2.02e7]}}
#: Overshoot allowed in the sweep, %: 1 % plus the 1 % force error a 1 % stiffer caliper gives.
SWEEP_OVERSHOOT_PCT = 2.0


@dataclasses.dataclass
class Run:
    """A run a criterion was judged on (``trace`` None: simulate ``spec`` to plot it)."""

    key: str
    spec: RunSpec
    trace: Trace | None
    title: str


@dataclasses.dataclass
class Context:
    """What the groups share: the law, where reruns go, the reference figures, the runs."""

    law: Law
    out: str                                     #: the report's directory, as the user gave it
    scenarios: int = SWEEP_SCENARIOS
    #: Reference figures by criterion name (None: this law is the reference).
    reference: dict[str, float | None] | None = None
    #: Runs the robustness sweep: ``(spec document, directory) -> metrics rows``.
    sweep: Callable[[dict[str, Any], Path], list[dict[str, Any]]] | None = None
    say: Callable[[str], None] = lambda msg: None
    runs: dict[str, Run] = dataclasses.field(default_factory=dict)
    #: The groups to score (:data:`GROUPS`), in any order; the report keeps the battery's.
    groups: tuple[str, ...] = ()
    #: What was not scored, in words (one line each: the report says it).
    skipped: list[str] = dataclasses.field(default_factory=list)

    def rerun_dir(self, key: str) -> str:
        return str(Path(self.out) / 'rerun' / key)

    def keep(self, key: str, spec: RunSpec, trace: Trace | None, title: str) -> str:
        """Keep a run under ``key`` (a scenario kept already keeps its key)."""
        for run in self.runs.values():
            if run.spec == spec:
                return run.key
        self.runs[key] = Run(key, spec, trace, title)
        return key

    def command(self, spec: RunSpec, key: str) -> str:
        return self.law.command(spec, self.rerun_dir(key))

    def reference_of(self, name: str, own: float | None) -> float | None:
        return own if self.reference is None else self.reference.get(name)


def simulate(ctx: Context, spec: RunSpec) -> Trace:
    """One scenario of the law (offline, or through ewb-bringup for an external law)."""
    from ewb_sim.trace import run_keeping_estimates
    if ctx.law.external:
        from ewb_sim.check.external import run_external
        return run_external(ctx.law, spec, Path(ctx.out)).trace
    return run_keeping_estimates(spec)


def _peak(trace: Trace) -> float:
    force = trace.clamp_force_N[np.isfinite(trace.clamp_force_N)]
    return float(np.max(force)) if force.size else math.inf


# -- 1. the paper's scenarios -------------------------------------------------------------------
def paper_group(ctx: Context) -> list[Criterion]:
    out = []
    for mu in PAPER_MU:
        spec = ctx.law.spec(force_N=SEVERE_N, mu_profile=repr(mu), duration_s=PAPER_DURATION_S)
        trace = simulate(ctx, spec)
        m = compute_metrics(trace)
        tag = f'mu{mu:g}'
        key = ctx.keep(f'paper_{tag}', spec, trace, f'paper, severe braking, mu_p {mu:g}')
        case = f'mu_p {mu:g}, {SEVERE_N / 1e3:g} kN step'
        rerun = ctx.command(spec, key)
        never = 'never settled in the 2 % band' if m['settling_time_s'] is None else ''
        sse = m['steady_state_error_N']
        energy = m['input_energy_J']
        name = f'paper.{tag}.input_energy_J'
        ref_energy = ctx.reference_of(name, energy)
        energy_limit = max(ENERGY_FACTOR * (ref_energy if ref_energy is not None else 0.0),
                           ENERGY_FLOOR_J)
        diverged = f'diverged at {trace.t[-1]:.3f} s' if trace.diverged else ''
        rows = [
            ('settling_time_s', 'settling time', m['settling_time_s'], Limit('<=', SETTLING_S),
             's', '.3f', never, "the paper's target settling time is 0.2-0.25 s (section 6)"),
            ('overshoot_pct', 'overshoot', m['overshoot_pct'], Limit('<=', OVERSHOOT_PCT), '%',
             '.2f', diverged, 'the overshoot the suite holds every law to (and the 12 V bound '
             'with it); the paper shows the adaptive law without overshoot'),
            ('steady_state_error_N', 'size of the steady-state error',
             None if sse is None else abs(sse), Limit('<=', STEADY_ERROR_N), 'N', '.0f', '',
             'mean over the last 5 % of the run, 0.5 % of the demand: robust tracking of the '
             "demand whatever mu_p, the paper's claim (the fixed-gain law misses by 1.8-3 %)"),
            ('input_energy_J', 'input energy', energy, Limit('<=', energy_limit), 'J', '.1f', '',
             f"integral of u i dt; at most {ENERGY_FACTOR:g}x what the paper's law (asmc) "
             f'spends on the case, at least {ENERGY_FLOOR_J:g} J (the paper compares laws at '
             'equal energy)'),
            ('peak_clamp_force_N', 'peak clamp force', _peak(trace), Limit('<=', MAX_FORCE_N),
             'N', '.0f', diverged, 'max_clamp_force_N of the parameter file: no run may exceed '
             'it'),
        ]
        for metric, title, figure, limit, unit, digits, detail, why in rows:
            name = f'paper.{tag}.{metric}'
            out.append(Criterion(name, 'paper', title, case, figure, limit, unit, rerun, why,
                                 digits, detail, ctx.reference_of(name, figure), key))
    return out


# -- 2. tracking: the 12 V bound, the ABS pattern, the frequency response -----------------------
def bound_group(ctx: Context) -> list[Criterion]:
    out = []
    base = ctx.law.spec(duration_s=BOUND_DURATION_S)
    for force, ratio_limit in BOUND_LIMITS.items():
        cases = []
        for mu in PAPER_MU:
            spec, trace, m = _bound_case(ctx, base, mu, force)
            cases.append((mu, spec, trace, m))

        def badness(case: tuple[float, RunSpec, Trace, dict[str, Any]]) -> float:
            m = case[3]
            if m['settling_to_bound'] is None or m['overshoot_pct'] > OVERSHOOT_PCT:
                return math.inf
            return float(m['settling_to_bound'])
        worst = max(cases, key=badness)
        mu, spec, trace, m = worst
        figure = badness(worst)
        detail = ''
        if math.isinf(figure):
            detail = (f'never settled at mu_p {mu:g}' if m['settling_time_s'] is None else
                      f'overshoot {m["overshoot_pct"]:.2f} % at mu_p {mu:g}, more than the '
                      f'{OVERSHOOT_PCT:g} % the bound allows')
        else:
            detail = (f'{1e3 * m["settling_time_s"]:.0f} ms against '
                      f'{1e3 * m["settling_bound_s"]:.0f} ms at mu_p {mu:g}')
        tag = f'{force / 1e3:g}kN'
        key = ctx.keep(f'bound_{tag}', spec, trace,
                       f'{force / 1e3:g} kN step against the 12 V bound, mu_p {mu:g}')
        name = f'bound.{tag}.settling_to_bound'
        fig = None if math.isinf(figure) else figure
        out.append(Criterion(
            name, 'tracking', 'settling / 12 V bound', f'{force / 1e3:g} kN step, worst of '
            f'mu_p {"/".join(f"{x:g}" for x in PAPER_MU)}', fig, Limit('<=', ratio_limit), 'x',
            ctx.command(spec, key),
            'settling over the least settling any input within 12 V can reach with <= 1 % '
            "overshoot (ewb-sim bound); the limit is the paper's law's worst ratio plus ~10 %",
            '.2f', detail, ctx.reference_of(name, fig), key))
    return out


def _bound_case(ctx: Context, base: RunSpec, mu: float,
                force: float) -> tuple[RunSpec, Trace, dict[str, Any]]:
    if not ctx.law.external:
        return law_against_bound(base, mu, force)
    from ewb_sim.bound import bound_for_spec
    from ewb_sim.spec import validate
    spec = validate(dataclasses.replace(base, force_N=force, mu_profile=repr(mu)))
    trace = simulate(ctx, spec)
    return spec, trace, compute_metrics(trace, bound_for_spec(spec))


def tracking_group(ctx: Context) -> list[Criterion]:
    out = []
    spec = ctx.law.spec(demand=ABS_DEMAND, mu_profile=repr(NOMINAL_MU), duration_s=ABS_DURATION_S)
    trace = simulate(ctx, spec)
    m = compute_metrics(trace)
    key = ctx.keep('tracking_abs', spec, trace, f'ABS-like demand {ABS_DEMAND}')
    name = 'tracking.abs.rms_error_N'
    out.append(Criterion(
        name, 'tracking', 'RMS tracking error', f'{ABS_DEMAND}, mu_p {NOMINAL_MU:g} (second '
        'half of the run)', m['tracking_rms_error_N'], Limit('<=', ABS_RMS_N), 'N',
        ctx.command(spec, key), 'an ABS modulation (release 10 %, hold low 30 %, re-apply '
        "40 %, hold 20 % of each 0.25 s cycle, 10 to 3 kN); 12 % of its peak: the motor's "
        'speed limits the release whatever the law does', '.0f',
        f'peak error {m["tracking_peak_error_N"]:.0f} N' if m['tracking_peak_error_N'] else '',
        ctx.reference_of(name, m['tracking_rms_error_N']), key))
    demand = f'sine:{BODE_MEAN_N!r},{BODE_AMPLITUDE_N!r},{BODE_HZ!r}'
    spec = ctx.law.spec(demand=demand, mu_profile=repr(NOMINAL_MU),
                        duration_s=run_duration_s(BODE_HZ))
    trace = simulate(ctx, spec)
    m = compute_metrics(trace)
    key = ctx.keep('tracking_bode', spec, trace, f'frequency response at {BODE_HZ:g} Hz')
    name = f'tracking.bode_{BODE_HZ:g}Hz.amplitude_ratio'
    lag = m['phase_lag_deg']
    out.append(Criterion(
        name, 'tracking', 'amplitude ratio |F_N| / |demand|',
        f'{BODE_MEAN_N / 1e3:g} +- {BODE_AMPLITUDE_N / 1e3:g} kN at {BODE_HZ:g} Hz, mu_p '
        f'{NOMINAL_MU:g}', m['amplitude_ratio'], Limit('in', *BODE_BAND), '',
        ctx.command(spec, key), 'one point of ewb-sim bode: the fundamental of the clamp force '
        'over that of the demand; -0.9 dB to +0.8 dB at 5 Hz, half the supply-limited '
        'frequency of this sine (11.7 Hz)', '.3f',
        f'phase lag {lag:.1f} deg' if lag is not None else '',
        ctx.reference_of(name, m['amplitude_ratio']), key))
    return out


# -- 3. robustness sweep ------------------------------------------------------------------------
def sweep_doc(law: Law, scenarios: int) -> dict[str, Any]:
    """The sweep spec (``ewb-sim sweep``) of the robustness group."""
    return {'scenarios': int(scenarios), 'seed': SWEEP_SEED,
            'chunk': max(50, min(500, -(-int(scenarios) // 8))),
            'base': {'controller': law.controller, 'reference': law.reference,
                     'sliding_law': law.sliding_law, 'force': SEVERE_N,
                     'duration': PAPER_DURATION_S},
            'vary': SWEEP_AXES,
            'criteria': {'settling_time_s': f'<= {SETTLING_S}',
                         'overshoot_pct': f'<= {SWEEP_OVERSHOOT_PCT}'}}


def _sweep_checks(row: dict[str, Any]) -> dict[str, tuple[bool, float]]:
    """Per criterion: (passed, badness) of one scenario's metrics (larger badness is worse)."""
    if row.get('error') or row.get('settling_time_s') is None and row.get('overshoot_pct') \
            is None:
        return {k: (False, math.inf) for k in ('settling', 'overshoot', 'force_limit')}
    settle = row['settling_time_s']
    overshoot = row['overshoot_pct']
    peak = SEVERE_N * (1.0 + overshoot / 100.0) if overshoot is not None else math.inf
    diverged = bool(row.get('diverged'))
    return {
        'settling': (settle is not None and settle <= SETTLING_S,
                     math.inf if settle is None else settle),
        'overshoot': (overshoot is not None and overshoot <= SWEEP_OVERSHOOT_PCT,
                      math.inf if overshoot is None else overshoot),
        'force_limit': (not diverged and peak <= MAX_FORCE_N, math.inf if diverged else peak)}


def sweep_group(ctx: Context) -> list[Criterion]:
    from ewb_sim.sweep import parse_sweep_spec, rerun_command, scenario_spec
    doc = sweep_doc(ctx.law, ctx.scenarios)
    spec = parse_sweep_spec(doc, 'ewb-check robustness sweep')
    values = spec.values()
    directory = Path(ctx.out) / 'sweep'
    if ctx.sweep is not None:
        rows = ctx.sweep(doc, directory)
    else:
        from ewb_sim.batch import run_metrics
        runs = [scenario_spec({**spec.base, **{k: values[k][i] for k in values}})
                for i in range(spec.total)]
        rows = [dict(m) for m in run_metrics(runs)]
    checks = [_sweep_checks(r) for r in rows]
    n = len(rows)
    out = []
    texts = {'settling': ('settling time <= 0.25 s', 'settling_time_s', 's', '.3f'),
             'overshoot': (f'overshoot <= {SWEEP_OVERSHOOT_PCT:g} %', 'overshoot_pct', '%',
                           '.2f'),
             'force_limit': (f'peak clamp force <= {MAX_FORCE_N / 1e3:g} kN, no divergence',
                             'overshoot_pct', '%', '.2f')}
    for what, (title, metric, unit, digits) in texts.items():
        passed = [c[what][0] for c in checks]
        rate = 100.0 * sum(passed) / n if n else math.nan
        j = max(range(n), key=lambda i: checks[i][what][1])
        scenario = {**spec.base, **{k: values[k][j] for k in values}}
        run = scenario_spec(scenario)
        key = ctx.keep(f'sweep_{what}', run, None, f'robustness sweep, worst {what} '
                       f'(scenario {j})')
        shown = rows[j].get(metric)
        worst = (f'mu_p {values["mu"][j]:.3f}, eta_p {values["eta"][j]:.3f}, K_C,p '
                 f'{values["kc"][j]:.4g} N/m: {metric} '
                 + ('none' if shown is None else format(shown, digits)) + f' {unit}')
        name = f'sweep.{what}.pass_rate_pct'
        out.append(Criterion(
            name, 'sweep', f'pass rate of {title}', f'{n} scenarios, mu_p 0.2-0.6, eta_p '
            '0.585-0.715, K_C,p +-1 %, 30 kN step', rate, Limit('>=', 100.0), '%',
            ctx.law.prefix() + rerun_command(scenario, ctx.rerun_dir(key)),
            'every scenario of the sweep (ewb-sim sweep, batched where the law is '
            "array-native): the paper's mu_p and eta_p spread, K_C within an end-of-line "
            'calibration', '.1f', f'worst: {worst}', ctx.reference_of(name, rate), key))
    ctx.say(f'robustness sweep: {n} scenarios')
    return out


# -- the whole battery --------------------------------------------------------------------------
#: The groups of the battery, in the report's order: ``--groups`` names them.
GROUPS = {'paper': 'paper scenarios', 'bound': '12 V bound',
          'tracking': 'ABS pattern and frequency response', 'sweep': 'robustness sweep',
          'faults': 'controller-side faults'}


def run_battery(ctx: Context) -> list[Criterion]:
    """Every group asked for (all of them by default), in the report's order."""
    from ewb_sim.check.faults import fault_group
    functions = {'paper': paper_group, 'bound': bound_group, 'tracking': tracking_group,
                 'sweep': sweep_group, 'faults': fault_group}
    criteria = []
    for name, label in GROUPS.items():
        if ctx.groups and name not in ctx.groups:
            continue
        if name == 'sweep' and ctx.law.external:
            ctx.skipped.append('robustness sweep (sweep.*): skipped, it runs offline and an '
                               'external controller only runs through ewb-bringup')
            ctx.say(ctx.skipped[-1])
            continue
        ctx.say(label)
        criteria += functions[name](ctx)
    return criteria


#: The reference figures of each sweep size and groups this process has scored, by name.
_REFERENCE: dict[tuple[int, tuple[str, ...]], dict[str, float | None]] = {}


def reference_figures(scenarios: int, groups: tuple[str, ...] = ()
                      ) -> dict[str, float | None]:
    """The suite's asmc on the same battery (the sweep batched in this process), by name;
    kept for the process (a test scores several laws)."""
    key = (scenarios, tuple(sorted(groups)))
    if key not in _REFERENCE:
        ctx = Context(REFERENCE_LAW, '.', scenarios, groups=groups)
        keep_reference(scenarios, run_battery(ctx), groups)
    return _REFERENCE[key]


def keep_reference(scenarios: int, criteria: list[Criterion],
                   groups: tuple[str, ...] = ()) -> None:
    """The reference law's own check: its figures are the reference column from now on."""
    _REFERENCE[(scenarios, tuple(sorted(groups)))] = {c.name: c.figure for c in criteria}
