"""The paper's scenarios (section 6, docs/design.md section 4), their numbers and figures.

:func:`reproduce` returns plain data (tests assert on it); :func:`write_report` renders it as
``report.md`` beside the PNG figures.
"""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path
from typing import Any, Callable

from ewb_sim.metrics import Trace, compute_metrics
from ewb_sim.spec import RunSpec, run_spec

__all__ = ['PAPER_TABLE1', 'PAPER_TABLE2', 'reproduce', 'write_report', 'ETA_PLUS_10_LOSS',
           'ETA_MINUS_10_LOSS', 'FULL_SMC_RATE_HZ', 'UNLIMITED_SUPPLY_V']

#: Table 1 as printed: mu_p -> (step, modified).
PAPER_TABLE1 = {0.2: (0.0016, 0.0017), 0.35: (7e-6, 8.5e-6), 0.6: (0.0046, 0.0045)}
#: Table 2 as printed: mu_p -> ("+10 % friction loss", "-10 % friction loss").
PAPER_TABLE2 = {0.2: (0.0164, 0.0164), 0.35: (0.0013, 0.0016), 0.6: (0.0173, 0.0314)}
#: Table 2's column labels are swapped against section 6.1's text (docs/design.md, erratum 5):
#: the printed "+10 % friction loss" column is reproduced by a plant efficiency of 0.715.
ETA_PLUS_10_LOSS = 0.715
ETA_MINUS_10_LOSS = 0.585
#: The full-model SMC inverts the 1.6 kHz wedge mode; it needs a fast loop (the paper's was
#: continuous-time Simulink). At 1 kHz it fails even with mu_c = mu_p.
FULL_SMC_RATE_HZ = 50000.0
#: Section 2.3 states no supply limit; Fig 2b's divergence is reproduced without one.
UNLIMITED_SUPPLY_V = 1.0e6

MU_TABLE = (0.2, 0.35, 0.6)
MU_ROBUST = (0.2, 0.35, 0.4, 0.6)
ETA_ROBUST = (0.585, 0.65, 0.715)
MU_PI = (0.2, 0.3, 0.35, 0.4, 0.5, 0.6)
SINE = 'sine:0.35,0.1,0.5'


def _run(spec: RunSpec) -> tuple[Trace, dict[str, Any]]:
    trace = run_spec(spec)
    return trace, compute_metrics(trace)


def reproduce(progress: Callable[[str], None] | None = None,
              figures_dir: Path | None = None, duration_s: float = 1.0) -> dict[str, Any]:
    """Run every scenario; return the tables and summaries. Figures go to ``figures_dir``."""
    say = progress or (lambda msg: None)
    out: dict[str, Any] = {}
    traces: dict[str, list[tuple[str, Trace]]] = {}

    say('Table 1: mu estimation error, mu_p in {0.2, 0.35, 0.6}')
    table1 = []
    for mu in MU_TABLE:
        row: dict[str, Any] = {'mu_p': mu, 'paper_step': PAPER_TABLE1[mu][0],
                               'paper_modified': PAPER_TABLE1[mu][1]}
        for ref, est in itertools.product(('step', 'modified'), ('taylor', 'exact')):
            trace, m = _run(RunSpec(reference=ref, estimator=est, mu_profile=repr(mu),
                                    duration_s=duration_s))
            row[f'{ref}_{est}'] = abs(m['mu_error_final'])
            if est == 'taylor':
                traces.setdefault('fig11' if ref == 'step' else 'fig15', []).append(
                    (f'mu_p = {mu}', trace))
                if ref == 'step':
                    traces.setdefault('fig7', []).append((f'mu_p = {mu}', trace))
        table1.append(row)
    out['table1'] = table1

    say('Table 2: mu estimation error with +-10 % screw friction loss')
    table2 = []
    for mu in MU_TABLE:
        row = {'mu_p': mu, 'paper_plus10': PAPER_TABLE2[mu][0],
               'paper_minus10': PAPER_TABLE2[mu][1]}
        for key, eta in (('plus10', ETA_PLUS_10_LOSS), ('minus10', ETA_MINUS_10_LOSS)):
            trace, m = _run(RunSpec(reference='step', mu_profile=repr(mu), eta=eta,
                                    duration_s=duration_s))
            row[key] = abs(m['mu_error_final'])
            traces.setdefault('fig12', []).append((f'mu_p = {mu}, eta_p = {eta}', trace))
        table2.append(row)
    out['table2'] = table2

    say('Robustness: adaptive SMC over mu_p x eta_p x demand x reference')
    robust = []
    for force, ref, mu, eta in itertools.product((30000.0, 20000.0, 5000.0),
                                                 ('step', 'modified'), MU_ROBUST, ETA_ROBUST):
        trace, m = _run(RunSpec(reference=ref, force_N=force, mu_profile=repr(mu), eta=eta,
                                duration_s=duration_s))
        robust.append({'force_N': force, 'reference': ref, 'mu_p': mu, 'eta_p': eta,
                       'settling_time_s': m['settling_time_s'],
                       'overshoot_pct': m['overshoot_pct'],
                       'max_abs_voltage_V': m['max_abs_voltage_V']})
        if force != 30000.0 and ref == 'step' and eta == 0.65:
            traces.setdefault(f'fig8_{int(force / 1000)}kN', []).append((f'mu_p = {mu}', trace))
        if force == 30000.0 and ref == 'modified' and eta == 0.65:
            traces.setdefault('fig14', []).append((f'mu_p = {mu}', trace))
    out['robustness'] = robust

    say('Sine pad friction 0.35 +- 0.1 at 0.5 Hz')
    sine = []
    for ref, est in itertools.product(('modified', 'step'), ('taylor', 'exact')):
        trace, m = _run(RunSpec(reference=ref, estimator=est, mu_profile=SINE,
                                duration_s=max(duration_s, 3.0)))
        sine.append({'reference': ref, 'estimator': est, 'mu_rms_error': m['mu_rms_error'],
                     'settling_time_s': m['settling_time_s'],
                     'overshoot_pct': m['overshoot_pct']})
        if est == 'taylor':
            traces.setdefault('fig9' if ref == 'step' else 'fig16', []).append((ref, trace))
    out['sine'] = sine

    say('Full-model SMC (eq 22), mu_c = 0.35, at 50 kHz')
    full = []
    for mu, supply in itertools.product((0.35, 0.4), (UNLIMITED_SUPPLY_V, None)):
        trace, m = _run(RunSpec(controller='full-smc', reference='step', mu_profile=repr(mu),
                                duration_s=0.5, rate_hz=FULL_SMC_RATE_HZ,
                                supply_limit_V=supply))
        s = trace.sliding_variable
        full.append({'mu_p': mu, 'supply_limit_V': supply if supply is not None else 12.0,
                     'settling_time_s': m['settling_time_s'], 'diverged': m['diverged'],
                     'max_abs_voltage_V': m['max_abs_voltage_V'],
                     'max_abs_sliding_variable': float(abs(s).max()) if s is not None else None,
                     'duration_s': float(trace.t[-1])})
        if supply is not None:
            traces.setdefault('fig2', []).append(
                (f'mu_c = 0.35, mu_p = {mu}' + (' (diverged)' if m['diverged'] else ''), trace))
    out['full_smc'] = full

    say('PI state-feedback baseline against the adaptive SMC, step reference')
    from ewb_sim.tuning import energy_matched_bandwidth
    out['pi_bandwidth_rad_s'] = energy_matched_bandwidth(RunSpec().params())
    compare = []
    for mu in MU_PI:
        row = {'mu_p': mu}
        for ctrl in ('pi', 'asmc'):
            trace, m = _run(RunSpec(controller=ctrl, reference='step', mu_profile=repr(mu),
                                    duration_s=duration_s))
            row[f'{ctrl}_settling_time_s'] = m['settling_time_s']
            row[f'{ctrl}_overshoot_pct'] = m['overshoot_pct']
            row[f'{ctrl}_input_energy_J'] = m['input_energy_J']
            if ctrl == 'pi':
                traces.setdefault('fig6', []).append((f'mu_p = {mu}', trace))
        compare.append(row)
    out['pi_vs_asmc'] = compare

    if figures_dir is not None:
        say('Figures')
        out['figures'] = _write_figures(traces, figures_dir)
    return out


_FIGURES = {
    'fig2': ('Fig 2: sliding variable of the full-model SMC (no supply limit)', None, None),
    'fig6': ('Fig 6: PI state-feedback, 30 kN step', 'clamp_force_N', 'clamp force [kN]'),
    'fig7': ('Fig 7: adaptive SMC, 30 kN step', 'clamp_force_N', 'clamp force [kN]'),
    'fig8_5kN': ('Fig 8a: adaptive SMC, 5 kN step', 'clamp_force_N', 'clamp force [kN]'),
    'fig8_20kN': ('Fig 8b: adaptive SMC, 20 kN step', 'clamp_force_N', 'clamp force [kN]'),
    'fig9': ('Fig 9: 0.5 Hz sine mu_p, step reference', None, None),
    'fig11': ('Fig 11: mu estimate, step reference', 'mu_hat', 'pad friction [-]'),
    'fig12': ('Fig 12: mu estimate with +-10 % screw loss', 'mu_hat', 'pad friction [-]'),
    'fig14': ('Fig 14: adaptive SMC, modified reference', 'clamp_force_N', 'clamp force [kN]'),
    'fig15': ('Fig 15: mu estimate, modified reference', 'mu_hat', 'pad friction [-]'),
    'fig16': ('Fig 16: 0.5 Hz sine mu_p, modified reference', None, None),
}


def _write_figures(traces: dict[str, list[tuple[str, Trace]]], directory: Path) -> list[str]:
    from ewb_sim.plots import plot_family, plot_run, plot_sliding_variable
    directory.mkdir(parents=True, exist_ok=True)
    names = []
    for key, (title, quantity, ylabel) in _FIGURES.items():
        if key not in traces:
            continue
        path = directory / f'{key}.png'
        if key == 'fig2':
            plot_sliding_variable(traces[key], path, title)
        elif quantity is None:
            plot_run(traces[key][0][1], path, title)
        else:
            plot_family(traces[key], path, quantity, title, ylabel or '',
                        true_mu=quantity == 'mu_hat')
        names.append(path.name)
    return names


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return 'never'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float):
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f'{v:.2e}'
        return f'{v:.{digits}f}'
    return str(v)


def write_report(results: dict[str, Any], path: Path) -> None:
    """Render :func:`reproduce`'s results as Markdown with the paper's values alongside."""
    L: list[str] = ["# Reproduction of the paper's results", '',
                    'Generated by `ewb-sim reproduce`. Nominal parameters (docs/design.md '
                    'section 3), mu_c = mu_0 = 0.35, eta_c = 0.65, 1 kHz control rate, 30 kN '
                    'unless noted. Estimation errors are |mu_hat - mu_p| at the end of a 1 s '
                    'run.', '',
                    '## Table 1: pad friction estimation error', '',
                    '| mu_p | paper step | ours step (Taylor) | ours step (exact) '
                    '| paper modified | ours modified (Taylor) | ours modified (exact) |',
                    '|---|---|---|---|---|---|---|']
    for r in results['table1']:
        L.append(f"| {r['mu_p']} | {_fmt(r['paper_step'])} | {_fmt(r['step_taylor'])} | "
                 f"{_fmt(r['step_exact'])} | {_fmt(r['paper_modified'])} | "
                 f"{_fmt(r['modified_taylor'])} | {_fmt(r['modified_exact'])} |")
    L += ['', '## Table 2: estimation error with screw friction loss (step reference)', '',
          f'The printed column labels are swapped against section 6.1 (docs/design.md, '
          f'erratum 5): "+10 % friction loss" is reproduced by eta_p = {ETA_PLUS_10_LOSS}, '
          f'"-10 %" by eta_p = {ETA_MINUS_10_LOSS}.', '',
          '| mu_p | paper +10 % | ours (eta_p 0.715) | paper -10 % | ours (eta_p 0.585) |',
          '|---|---|---|---|---|']
    for r in results['table2']:
        L.append(f"| {r['mu_p']} | {_fmt(r['paper_plus10'])} | {_fmt(r['plus10'])} | "
                 f"{_fmt(r['paper_minus10'])} | {_fmt(r['minus10'])} |")
    L += ['', '## Robustness of the adaptive SMC (Fig 7, 8, 10, 14)', '',
          'Worst case over mu_p in {0.2, 0.35, 0.4, 0.6} and eta_p in {0.585, 0.65, 0.715}.', '',
          '| demand | reference | worst settling [s] | worst overshoot [%] | max abs(u) [V] |',
          '|---|---|---|---|---|']
    rob = results['robustness']
    for force, ref in itertools.product((30000.0, 20000.0, 5000.0), ('step', 'modified')):
        rows = [r for r in rob if r['force_N'] == force and r['reference'] == ref]
        settle = [r['settling_time_s'] for r in rows]
        worst = None if any(s is None for s in settle) else max(settle)
        L.append(f'| {force / 1000:g} kN | {ref} | {_fmt(worst, 3)} | '
                 f"{_fmt(max(r['overshoot_pct'] for r in rows), 3)} | "
                 f"{_fmt(max(r['max_abs_voltage_V'] for r in rows), 2)} |")
    L += ['', '## Sine pad friction (Fig 9, 16): 0.35 +- 0.1 at 0.5 Hz, 3 s', '',
          'RMS of mu_hat - mu_p after 0.5 s; the paper reports about 0.025 (Fig 16b).', '',
          '| reference | estimator | RMS error | settling [s] | overshoot [%] |',
          '|---|---|---|---|---|']
    for r in results['sine']:
        L.append(f"| {r['reference']} | {r['estimator']} | {_fmt(r['mu_rms_error'])} | "
                 f"{_fmt(r['settling_time_s'], 3)} | {_fmt(r['overshoot_pct'], 3)} |")
    L += ['', '## Full-model SMC (Fig 2-4), mu_c = 0.35, 50 kHz', '',
          'Section 2.3 names no supply limit; with one the inconsistent case cannot grow without '
          'bound but still fails to track (bang-bang at the limit, s far off the surface).', '',
          '| mu_p | supply limit [V] | diverged | settling [s] | max abs(s) [m/s^3] '
          '| max abs(u) [V] | simulated [s] |', '|---|---|---|---|---|---|---|']
    for r in results['full_smc']:
        L.append(f"| {r['mu_p']} | {_fmt(r['supply_limit_V'], 0)} | {_fmt(r['diverged'])} | "
                 f"{_fmt(r['settling_time_s'], 3)} | {_fmt(r['max_abs_sliding_variable'])} | "
                 f"{_fmt(r['max_abs_voltage_V'], 2)} | {_fmt(r['duration_s'], 3)} |")
    L += ['', '## PI state-feedback baseline (Fig 6) against the adaptive SMC (Fig 7)', '',
          f"Step reference. The baseline's bandwidth ({results['pi_bandwidth_rad_s']:.1f} rad/s) "
          "gives it the adaptive SMC's input energy at mu_p = mu_c (section 6).", '',
          '| mu_p | PI settling [s] | PI overshoot [%] | ASMC settling [s] | ASMC overshoot [%] '
          '| PI energy [J] | ASMC energy [J] |', '|---|---|---|---|---|---|---|']
    for r in results['pi_vs_asmc']:
        L.append(f"| {r['mu_p']} | {_fmt(r['pi_settling_time_s'], 3)} | "
                 f"{_fmt(r['pi_overshoot_pct'], 3)} | {_fmt(r['asmc_settling_time_s'], 3)} | "
                 f"{_fmt(r['asmc_overshoot_pct'], 3)} | {_fmt(r['pi_input_energy_J'], 2)} | "
                 f"{_fmt(r['asmc_input_energy_J'], 2)} |")
    pi_ov = [r['pi_overshoot_pct'] for r in results['pi_vs_asmc']]
    as_ov = [r['asmc_overshoot_pct'] for r in results['pi_vs_asmc']]
    L += ['', f'Overshoot spread (max - min): PI {max(pi_ov) - min(pi_ov):.3f} points, '
          f'adaptive SMC {max(as_ov) - min(as_ov):.3f} points.']
    if results.get('figures'):
        L += ['', '## Figures', '']
        for name in results['figures']:
            L.append(f'![{name}]({name})')
    path.write_text('\n'.join(L) + '\n')


def main_reproduce(out: Path, as_json: bool) -> int:
    def say(msg: str) -> None:
        print(f'[reproduce] {msg}', file=sys.stderr, flush=True)
    results = reproduce(say, figures_dir=out)
    write_report(results, out / 'report.md')
    (out / 'results.json').write_text(json.dumps(results, indent=2) + '\n')
    if as_json:
        print(json.dumps(results, indent=2))
    else:
        print(f'report: {out / "report.md"}')
    return 0

