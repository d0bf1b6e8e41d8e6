"""``ewb-sim bode``: the closed loop's frequency response, clamp force to demand, as a PNG.

Each point is one closed-loop run of ``sine:MEAN,AMP,HZ`` from rest, long enough that its
second half holds at least :data:`MIN_PERIODS` whole periods after :data:`SETTLE_S`; amplitude
ratio and phase lag are the run's own tracking figures (:func:`ewb_sim.metrics.tracking_figures`,
what ``ewb-sim run``, ``ewb-bringup`` and ``ewb-bag metrics`` report), so the plot and a single
run agree. The response is amplitude dependent (the supply saturates): it is drawn at the stated
amplitude and mean, next to the supply-limited frequency of that sine
(:func:`ewb_sim.bound.sine_tracking_limit`) for each mu_p.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Sequence

from ewb_sim.bound import sine_tracking_limit
from ewb_sim.metrics import compute_metrics
from ewb_sim.spec import RunSpec, SpecError, run_spec, validate

__all__ = ['frequency_response', 'bandwidth_hz', 'plot_bode', 'add_bode_parser', 'main_bode',
           'DEFAULT_FREQUENCIES_HZ']

#: Start-up allowed before the second half of a run begins, s.
SETTLE_S = 0.3
#: Whole periods the second half of a run holds at least.
MIN_PERIODS = 3
DEFAULT_FREQUENCIES_HZ = (1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 12.0, 14.0, 17.0, 20.0, 28.0,
                          40.0)
_HALF_POWER = 1.0 / math.sqrt(2.0)


def run_duration_s(hz: float) -> float:
    """Long enough for the start-up and MIN_PERIODS whole periods in the second half."""
    return 2.0 * max(SETTLE_S, (MIN_PERIODS + 0.5) / hz)


def frequency_response(base: RunSpec, mean_N: float, amplitude_N: float,
                       frequencies_hz: Sequence[float]) -> list[dict[str, Any]]:
    """One row per frequency: amplitude ratio, phase lag (deg), RMS error, max |u|."""
    rows = []
    for hz in frequencies_hz:
        spec = validate(dataclasses.replace(
            base, demand=f'sine:{mean_N!r},{amplitude_N!r},{hz!r}',
            duration_s=run_duration_s(hz)))
        m = compute_metrics(run_spec(spec))
        rows.append({'frequency_hz': hz, 'amplitude_ratio': m['amplitude_ratio'],
                     'phase_lag_deg': m['phase_lag_deg'],
                     'tracking_rms_error_N': m['tracking_rms_error_N'],
                     'max_abs_voltage_V': m['max_abs_voltage_V']})
    return rows


def bandwidth_hz(rows: Sequence[dict[str, Any]]) -> float | None:
    """The first frequency where the amplitude ratio falls below 1/sqrt(2) (-3 dB),
    interpolated in log-log between the points around it; None if it never does."""
    pts = [(r['frequency_hz'], r['amplitude_ratio']) for r in rows
           if r['amplitude_ratio'] is not None]
    for (f0, a0), (f1, a1) in zip(pts, pts[1:]):
        if a0 >= _HALF_POWER > a1:
            x = (math.log(_HALF_POWER) - math.log(a0)) / (math.log(a1) - math.log(a0))
            return math.exp(math.log(f0) + x * (math.log(f1) - math.log(f0)))
    if pts and pts[0][1] < _HALF_POWER:
        return pts[0][0]
    return None


def plot_bode(curves: Sequence[dict[str, Any]], path: Path, title: str) -> None:
    """Amplitude ratio (dB) and phase lag against frequency, one colour per mu_p, one line
    style per law; the supply-limited frequency of each mu_p as a dotted vertical line."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax_a, ax_p) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    colours: dict[float, str] = {}
    styles = ('-', '--', '-.', ':')
    laws = list(dict.fromkeys(c['law'] for c in curves))
    for c in curves:
        colour = colours.setdefault(c['pad_mu'], f'C{len(colours)}')
        ls = styles[laws.index(c['law']) % len(styles)]
        f = [r['frequency_hz'] for r in c['rows']]
        a = [20 * math.log10(r['amplitude_ratio']) if r['amplitude_ratio'] else math.nan
             for r in c['rows']]
        ph = [r['phase_lag_deg'] if r['phase_lag_deg'] is not None else math.nan
              for r in c['rows']]
        bw = c['bandwidth_hz']
        label = (f'{c["law"]}, $\\mu_p$ = {c["pad_mu"]:g}: -3 dB at '
                 + (f'{bw:.1f} Hz' if bw else f'> {max(f):g} Hz'))
        ax_a.semilogx(f, a, ls, color=colour, marker='o', ms=3, label=label)
        ax_p.semilogx(f, ph, ls, color=colour, marker='o', ms=3)
    ax_a.axhline(-3.0, color='k', lw=0.8, ls='--')
    bottom = ax_a.get_ylim()[0]
    for mu, colour in colours.items():
        limit = next(c['supply_limit_hz'] for c in curves if c['pad_mu'] == mu)
        for ax in (ax_a, ax_p):
            ax.axvline(limit, color=colour, ls=':', lw=1.2)
        ax_a.text(limit, bottom, f' {limit:.1f} Hz', color=colour, fontsize=7, rotation=90,
                  va='bottom', ha='right')
    ax_a.set_ylabel('amplitude ratio [dB]')
    ax_a.legend(fontsize=7, loc='center left')
    ax_p.set_ylabel('phase lag [deg]')
    ax_p.set_xlabel('demand frequency [Hz]  (dotted: supply-limited sine, same amplitude)')
    for ax in (ax_a, ax_p):
        ax.grid(True, which='both', alpha=0.3)
    ax_a.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _floats(option: str, text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise SpecError(f'{option}={text!r}: expected numbers separated by commas') from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise SpecError(f'{option}={text!r}: expected numbers > 0')
    return values


def add_bode_parser(sub: Any) -> None:
    """The ``bode`` subcommand of ``ewb-sim``."""
    from ewb_controller.asmc import SLIDING_LAWS
    from ewb_controller.factory import controller_names
    p = sub.add_parser('bode', help='closed-loop frequency response of clamp force to a sine '
                       'demand (PNG and JSON), next to the supply-limited frequency')
    p.add_argument('--mean', type=float, default=15000.0, metavar='N',
                   help='mean of the sine demand [%(default)s]')
    p.add_argument('--amplitude', type=float, default=3000.0, metavar='N',
                   help='amplitude of the sine demand [%(default)s]')
    p.add_argument('--freqs', default=','.join(f'{f:g}' for f in DEFAULT_FREQUENCIES_HZ),
                   metavar='HZ[,HZ...]', help='frequencies [%(default)s]')
    p.add_argument('--mu', default='0.2,0.35,0.6', metavar='X[,X...]',
                   help='plant pad friction mu_p, one curve each [%(default)s]')
    p.add_argument('--sliding-law', default=','.join(SLIDING_LAWS), metavar='LAW[,LAW...]',
                   help=f'SMC sliding law(s), one line style each: {", ".join(SLIDING_LAWS)} '
                   '[%(default)s]')
    p.add_argument('--controller', default='asmc', metavar='LAW',
                   help=f'control law: {", ".join(controller_names())}, or a plug-in '
                   'package.module:Class [%(default)s]')
    p.add_argument('--reference', choices=('step', 'modified'), default='step',
                   help='reference shaping (the modified one is a step shaper: it smooths a '
                   'sine away) [%(default)s]')
    p.add_argument('--eta', type=float, default=0.65, metavar='X',
                   help='plant screw efficiency eta_p [%(default)s]')
    p.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                   help='control rate [%(default)s]')
    p.add_argument('--params', default=None, metavar='FILE.yaml',
                   help='parameter file overriding the shipped nominal set')
    p.add_argument('--out', required=True, metavar='DIR', help='output directory: bode.png, '
                   'bode.json')


def main_bode(args: Any, out: Path) -> int:
    """``ewb-sim bode``; raises SpecError (the caller exits 2) before any run."""
    freqs = sorted(_floats('--freqs', args.freqs))
    mus = _floats('--mu', args.mu)
    smc = args.controller in ('asmc', 'smc')
    # The sliding law is the SMC's; any other law gives one set of curves.
    laws = [v.strip() for v in args.sliding_law.split(',') if v.strip()] if smc else ['paper']
    if not (math.isfinite(args.amplitude) and args.amplitude > 0):
        raise SpecError(f'--amplitude={args.amplitude!r}: must be a finite number > 0')
    if not (math.isfinite(args.mean) and args.mean - args.amplitude >= 0):
        raise SpecError(f'--mean={args.mean!r}: must be at least the amplitude '
                        f'{args.amplitude:g} N (a clamp force is >= 0)')
    bases = []
    for law in laws:
        for mu in mus:
            bases.append(validate(RunSpec(
                controller=args.controller, reference=args.reference, mu_profile=repr(mu),
                eta=args.eta, rate_hz=args.rate, params_path=args.params, sliding_law=law,
                demand=f'sine:{args.mean!r},{args.amplitude!r},{freqs[0]!r}',
                duration_s=run_duration_s(freqs[0]))))
    curves = []
    for base in bases:
        mu = float(base.mu_profile)
        rows = frequency_response(base, args.mean, args.amplitude, freqs)
        limit = sine_tracking_limit(base.plant_params(), mu, args.mean, args.amplitude,
                                    screw_efficiency=base.eta)
        curves.append({'law': base.sliding_law if smc else args.controller,
                       'pad_mu': mu, 'rows': rows,
                       'bandwidth_hz': bandwidth_hz(rows), 'supply_limit_hz': limit})
        bw = curves[-1]['bandwidth_hz']
        print(f'ewb-sim bode: {curves[-1]["law"]}, mu_p {mu:g}: -3 dB at '
              + (f'{bw:.2f} Hz' if bw else f'> {freqs[-1]:g} Hz')
              + f'; supply-limited sine {limit:.2f} Hz', flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'bode.json').write_text(json.dumps({
        'mean_N': args.mean, 'amplitude_N': args.amplitude, 'controller': args.controller,
        'reference': args.reference, 'eta': args.eta, 'rate_hz': args.rate,
        'curves': curves}, indent=2) + '\n')
    title = (f'clamp force / demand, sine {args.mean / 1e3:g} $\\pm$ {args.amplitude / 1e3:g} '
             f'kN, {args.controller}, {args.reference} reference, $\\eta_p$ = {args.eta:g}')
    plot_bode(curves, out / 'bode.png', title)
    print(f'bode: {out / "bode.png"}, {out / "bode.json"}')
    return 0
