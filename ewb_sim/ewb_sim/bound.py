"""What the actuator allows: the 12 V time-optimal settling and the supply-limited sine.

Both are properties of the plant and its supply alone, computed on the exact model the
simulator integrates (the full model of eq 12-13, zero-order hold at the control period), so
any law's figures can be put next to them:

* :func:`settling_bound` - the least settling time, as the project measures it (the last
  sample outside +-2 % of the demand, docs/design.md section 4), of any input sequence with
  ``|u| <= U_max`` from rest, with the same overshoot limit the laws are held to. For a fixed
  number of steps N the sampled clamp force is linear in the inputs, so "settled from sample N
  on and at rest after ``hold_periods`` more" is a linear feasibility problem; the least
  feasible N is found by bisection (feasibility is monotone in N: a settled plant can be held).
* :func:`max_force_after` - the largest clamp force reachable at sample n (a linear program
  whose optimum is bang-bang), which the tests check against a brute-force search.
* :func:`sine_tracking_limit` - the highest frequency at which ``MEAN + AMP sin(w t)`` can be
  tracked exactly in steady state within the supply: the input that produces it is
  ``u_mean + |1/G(jw)| AMP sin(w t + .)`` (G: the full model's voltage-to-clamp-force
  response; valid for the open-loop unstable mu_p > tan(alpha) as well, as the periodic solution
  exists wherever jw is no pole), so the limit is where ``|u_mean| + AMP/|G(jw)|`` reaches
  U_max. At ±3 kN around 15 kN the back-EMF (the motor's speed limit: the slew) and the inertia
  take about equal shares of it.

The bound of an ``ewb-sim run`` or ``ewb-bringup`` scenario (:func:`bound_for_spec`) is kept on
disk (:func:`_bound_s`): every run's summary puts its settling next to the bound, and importing
scipy.optimize alone costs a run ~0.45 s of its ~1 s of outputs (of 0.8 s with the solve).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import toeplitz

from ewb_plant.discretize import zoh_discretize
from ewb_plant.model import full_model
from ewb_plant.params import EWBParams
from ewb_sim.metrics import SETTLING_BAND
from ewb_sim.runner import CONTROL_RATE_HZ

__all__ = ['SettlingBound', 'settling_bound', 'max_force_after', 'sine_tracking_limit',
           'hold_voltage', 'bound_for_spec', 'law_against_bound', 'add_bound_parser', 'main_bound',
           'MAX_OVERSHOOT', 'HOLD_PERIODS']

#: Overshoot the laws are held to: the bound obeys it too.
MAX_OVERSHOOT = 0.01
#: Periods after settling at whose end the plant must be at rest on the demand.
HOLD_PERIODS = 30
#: Give up above this many periods (a demand the supply can hold but hardly reach).
MAX_PERIODS = 20000
#: Margin inside each band edge, relative to the demand.
EDGE = 1e-6


@dataclasses.dataclass(frozen=True)
class SettlingBound:
    """The time-optimal settling of one step and an input sequence that achieves it."""

    settling_time_s: float        #: ``steps * period``: settled from that sample on
    steps: int
    voltage_V: np.ndarray         #: the inputs, one per period (``steps + HOLD_PERIODS``)
    clamp_force_N: np.ndarray     #: sampled clamp force, samples 0 .. len(voltage_V)
    hold_voltage_V: float         #: the equilibrium input at the demand


class _Model:
    """Markov parameters of the sampled clamp force and the state, from rest."""

    def __init__(self, params: EWBParams, pad_mu: float, screw_efficiency: float | None,
                 period_s: float) -> None:
        self.m = full_model(params, pad_mu, screw_efficiency)
        self.step = zoh_discretize(self.m.A, self.m.B, period_s)
        self._impulse = np.zeros((0, 5))

    def impulse(self, n: int) -> np.ndarray:
        """``Ad^j Bd`` for j < n, shape (n, 5)."""
        have = len(self._impulse)
        if have < n:
            rows = [self._impulse] if have else []
            v = (self.step.Ad @ self._impulse[-1] if have else self.step.Bd[:, 0])
            extra = np.zeros((n - have, 5))
            for j in range(n - have):
                extra[j] = v
                v = self.step.Ad @ v
            self._impulse = np.vstack([*rows, extra])
        return self._impulse[:n]

    def force_matrix(self, n: int) -> np.ndarray:
        """(n + 1, n): sampled clamp force 0..n = this @ u (lower triangular Toeplitz)."""
        h = self.impulse(n) @ self.m.C[0]
        return toeplitz(np.r_[0.0, h], np.zeros(n))

    def equilibrium(self, force_N: float) -> tuple[np.ndarray, float]:
        k = np.zeros((6, 6))
        k[:5, :5] = self.m.A
        k[:5, 5] = self.m.B[:, 0]
        k[5, :5] = self.m.C[0]
        sol = np.linalg.solve(k, np.r_[np.zeros(5), force_N])
        return sol[:5], float(sol[5])


def hold_voltage(params: EWBParams, pad_mu: float, force_N: float,
                 screw_efficiency: float | None = None) -> float:
    """The constant voltage that holds ``force_N`` at rest (the full model's equilibrium), V."""
    return _Model(params, pad_mu, screw_efficiency, 1e-3).equilibrium(force_N)[1]


def _supply(params: EWBParams, supply_V: float | None) -> float:
    u = params.supply_voltage_max_V if supply_V is None else float(supply_V)
    if not (math.isfinite(u) and u > 0):
        raise ValueError(f'supply_V={supply_V!r}: must be a finite number > 0')
    return u


def settling_bound(params: EWBParams, pad_mu: float, demand_N: float, *,
                   screw_efficiency: float | None = None, rate_hz: float = CONTROL_RATE_HZ,
                   supply_V: float | None = None, band: float = SETTLING_BAND,
                   max_overshoot: float = MAX_OVERSHOOT,
                   hold_periods: int = HOLD_PERIODS) -> SettlingBound:
    """The 12 V (``supply_V``) time-optimal settling of a step to ``demand_N`` from rest.

    Settled at sample N means: every sampled clamp force from N to ``N + hold_periods`` within
    ``demand (1 +- band)``, none at all above ``demand (1 + max_overshoot)``, and the plant at
    rest on the demand at ``N + hold_periods`` (from there the hold voltage keeps it). Raises
    ``ValueError`` if the supply cannot hold the demand.
    """
    if not (math.isfinite(demand_N) and demand_N > 0):
        raise ValueError(f'demand_N={demand_N!r}: must be a finite number > 0')
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f'rate_hz={rate_hz!r}: must be > 0')
    u_max = _supply(params, supply_V)
    model = _Model(params, pad_mu, screw_efficiency, 1.0 / rate_hz)
    x_eq, u_eq = model.equilibrium(demand_N)
    if abs(u_eq) > u_max:
        raise ValueError(f'holding {demand_N:g} N at mu_p={pad_mu:g} needs {u_eq:.3g} V, '
                         f'beyond the {u_max:g} V supply')

    def solve(steps: int) -> np.ndarray | None:
        n = steps + hold_periods
        g = model.force_matrix(n) / demand_N        # normalised force, samples 0..n
        # The overshoot counts at every sample; a hair inside each edge, so that a replay
        # through the simulator lands inside it too.
        a_ub = np.vstack([g, -g[steps:]])
        b_ub = np.r_[np.full(n + 1, 1.0 + min(band, max_overshoot) - EDGE),
                     np.full(n + 1 - steps, -(1.0 - band + EDGE))]
        a_eq = model.impulse(n)[::-1].T               # x_n = sum_j Ad^(n-1-j) Bd u_j
        scale = np.max(np.abs(a_eq), axis=1)          # states in m, rad, A: rows of one size
        from scipy.optimize import linprog
        res = linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq / scale[:, None],
                      b_eq=x_eq / scale, bounds=[(-u_max, u_max)] * n, method='highs')
        return res.x if res.status == 0 else None

    lo, hi = 0, 1
    best = solve(hi)
    while best is None:
        lo, hi = hi, 2 * hi
        if hi > MAX_PERIODS:
            raise ValueError(f'{demand_N:g} N at mu_p={pad_mu:g}: not settled within '
                             f'{MAX_PERIODS} periods')
        best = solve(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        found = solve(mid)
        if found is None:
            lo = mid
        else:
            hi, best = mid, found
    force = model.force_matrix(len(best)) @ best
    return SettlingBound(settling_time_s=hi / rate_hz, steps=hi, voltage_V=best,
                         clamp_force_N=force, hold_voltage_V=u_eq)


def max_force_after(params: EWBParams, pad_mu: float, steps: int, *,
                    screw_efficiency: float | None = None, rate_hz: float = CONTROL_RATE_HZ,
                    supply_V: float | None = None) -> tuple[float, np.ndarray]:
    """The largest sampled clamp force at sample ``steps`` from rest under ``|u| <= U_max``,
    and the inputs that reach it (bang-bang: a linear objective on a box)."""
    u_max = _supply(params, supply_V)
    model = _Model(params, pad_mu, screw_efficiency, 1.0 / rate_hz)
    row = model.force_matrix(steps)[steps]
    from scipy.optimize import linprog
    res = linprog(-row, bounds=[(-u_max, u_max)] * steps, method='highs')
    return float(row @ res.x), res.x


def sine_tracking_limit(params: EWBParams, pad_mu: float, mean_N: float, amplitude_N: float,
                        *, screw_efficiency: float | None = None,
                        supply_V: float | None = None, max_hz: float = 500.0) -> float:
    """The highest frequency (Hz) at which ``mean_N + amplitude_N sin(w t)`` can be tracked in
    steady state with ``|u| <= U_max`` (0 if not even the mean and the amplitude can be held;
    ``max_hz`` if nothing below it is out of reach)."""
    u_max = _supply(params, supply_V)
    m = full_model(params, pad_mu, screw_efficiency)
    eye = np.eye(m.nstates)
    b, c = m.B[:, 0], m.C[0]

    def gain(hz: float) -> float:
        return abs(complex(c @ np.linalg.solve(2j * math.pi * hz * eye - m.A, b)))
    u_mean = mean_N / m.dc_gain()

    def needed(hz: float) -> float:
        return abs(u_mean) + abs(amplitude_N) / gain(hz)
    if needed(1e-3) > u_max:
        return 0.0
    grid = np.geomspace(1e-3, max_hz, 200)
    over = [hz for hz in grid if needed(hz) > u_max]
    if not over:
        return max_hz
    hi = over[0]
    lo = grid[max(0, int(np.searchsorted(grid, hi)) - 1)]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if needed(mid) > u_max:
            hi = mid
        else:
            lo = mid
    return float(lo)


# -- ewb-sim bound, and the bound of an ewb-sim run --------------------------------------------
def bound_for_spec(spec: Any) -> float | None:
    """The settling bound (s) for an ``ewb-sim run`` scenario, where one applies: a step from
    rest at t = 0 (``--force``, or ``--demand step:F``), a constant mu_p, closed loop."""
    from ewb_controller.demand_profiles import parse_demand_profile
    if spec.voltage_profile is not None:
        return None
    try:
        pad_mu = float(spec.mu_profile)
    except ValueError:
        return None
    kind, _, rest = spec.demand_profile.partition(':')
    values = rest.split(',')
    if kind != 'step' or (len(values) == 2 and float(values[1]) != 0.0):
        return None
    force = parse_demand_profile(spec.demand_profile)(0.0)
    if not force > 0.0:
        return None
    return _bound_s(spec.plant_params(), pad_mu, force, spec.eta, spec.rate_hz)


def cache_dir() -> Path:
    """Where bounds are kept: ``$EWB_CACHE_DIR``, else ``$XDG_CACHE_HOME/ewb`` (``~/.cache``)."""
    if os.environ.get('EWB_CACHE_DIR'):
        return Path(os.environ['EWB_CACHE_DIR'])
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'ewb'


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """The digest of the sources a bound depends on: a cached bound is one of this very code."""
    import ewb_plant.discretize
    import ewb_plant.model
    import ewb_plant.params
    h = hashlib.sha256()
    for module in (__file__, ewb_plant.model.__file__, ewb_plant.discretize.__file__,
                   ewb_plant.params.__file__):
        h.update(Path(str(module)).read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=256)
def _bound_s(params: EWBParams, pad_mu: float, force_N: float, screw_efficiency: float,
             rate_hz: float) -> float | None:
    """The bound of one step, kept in memory and on disk (a file per step, keyed by the inputs
    and the code's digest, written whole or not at all): a law scored against it runs the
    same steps again, and so does every run of a test suite. A cache that cannot be read or
    written is no cache: the bound is computed."""
    key = hashlib.sha256(repr((_code_digest(), params, pad_mu, force_N, screw_efficiency,
                               rate_hz)).encode()).hexdigest()[:32]
    path = cache_dir() / 'bounds' / f'{key}.json'
    try:
        value = json.loads(path.read_text())['settling_time_s']
        return None if value is None else float(value)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    try:
        value = settling_bound(params, pad_mu, force_N, screw_efficiency=screw_efficiency,
                               rate_hz=rate_hz).settling_time_s
    except ValueError:
        value = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(json.dumps({'settling_time_s': value}))
        tmp.replace(path)
    except OSError:
        pass
    return value


def law_against_bound(base: Any, pad_mu: float, force_N: float) -> tuple[Any, Any, dict[str, Any]]:
    """A step of ``force_N`` from rest at mu_p ``pad_mu`` with the law of ``base`` (a RunSpec:
    law, plant, run length): ``(spec, trace, metrics)``, the metrics with the step's bound
    (``settling_bound_s``, ``settling_to_bound``)."""
    from ewb_sim.metrics import compute_metrics
    from ewb_sim.spec import validate
    from ewb_sim.trace import run_keeping_estimates
    spec = validate(dataclasses.replace(base, force_N=float(force_N), demand=None,
                                        mu_profile=repr(float(pad_mu))))
    trace = run_keeping_estimates(spec)
    return spec, trace, compute_metrics(trace, bound_for_spec(spec))


def _floats(option: str, text: str, lo: float, hi: float) -> list[float]:
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise ValueError(f'{option}={text!r}: expected numbers separated by commas') from None
    if not values:
        raise ValueError(f'{option}={text!r}: no value')
    for v in values:
        if not (math.isfinite(v) and lo < v <= hi):
            raise ValueError(f'{option}={text!r}: {v:g} is not in ({lo:g}, {hi:g}]')
    return values


def add_bound_parser(sub: Any) -> None:
    """The ``bound`` subcommand of ``ewb-sim``."""
    p = sub.add_parser('bound', help='the 12 V time-optimal settling of a step, and the '
                       'supply-limited tracking of a sine, for the parameter set')
    p.add_argument('--force', default='5000,10000,20000,30000', metavar='N[,N...]',
                   help='step demands in N [%(default)s]')
    p.add_argument('--mu', default='0.2,0.35,0.6', metavar='X[,X...]',
                   help='plant pad friction mu_p [%(default)s]')
    p.add_argument('--eta', type=float, default=None, metavar='X',
                   help='plant screw efficiency eta_p [from the parameter file]')
    p.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                   help='control rate: inputs held over 1/rate, settling on its samples '
                   '[%(default)s]')
    p.add_argument('--params', default=None, metavar='FILE.yaml',
                   help='parameter file overriding the shipped nominal set')
    p.add_argument('--supply-limit', type=float, default=None, metavar='V',
                   help='override the supply limit U_max of the parameter file')
    p.add_argument('--sine', default=None, metavar='MEAN,AMP',
                   help='also the highest frequency at which MEAN + AMP sin(w t) N can be '
                   'tracked within the supply')
    p.add_argument('--controller', default=None, metavar='LAW',
                   help='also run each step with this law (a built-in name, a plug-in '
                   'package.module:Class or an entry point) and put its settling next to the '
                   'bound')
    p.add_argument('--reference', choices=('step', 'modified'), default='step',
                   help="with --controller: the built-in SMC's reference shaping [%(default)s]")
    p.add_argument('--sliding-law', default='paper', metavar='LAW',
                   help="with --controller: the built-in SMC's sliding law [%(default)s]")
    p.add_argument('--duration', type=float, default=0.5, metavar='S',
                   help='with --controller: simulated time of each step [%(default)s]')
    p.add_argument('--json', action='store_true', help='print the figures as JSON')


def main_bound(args: Any) -> int:
    """``ewb-sim bound``: raises ValueError (the caller exits 2) naming a bad option."""
    import json

    from ewb_plant.params import ParameterError, load_params
    try:
        params = load_params(args.params)
    except ParameterError as exc:
        raise ValueError(f'--params {args.params or "nominal parameters"}: {exc}') from None
    except OSError as exc:
        raise ValueError(f'--params={args.params!r}: cannot read: {exc.strerror}') from None
    if args.supply_limit is not None:
        if not (math.isfinite(args.supply_limit) and args.supply_limit > 0):
            raise ValueError(f'--supply-limit={args.supply_limit!r}: must be a finite number > 0')
        params = params.replace(supply_voltage_max_V=args.supply_limit)
    forces = _floats('--force', args.force, 0.0, params.max_clamp_force_N)
    mus = _floats('--mu', args.mu, -math.inf, math.inf)
    eta = params.screw_efficiency if args.eta is None else args.eta
    if not (math.isfinite(eta) and 0 < eta <= 1):
        raise ValueError(f'--eta={args.eta!r}: must lie in (0, 1]')
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ValueError(f'--rate={args.rate!r}: must be a finite number > 0')
    sine = None
    if args.sine is not None:
        sine = _floats('--sine', args.sine, -1.0, params.max_clamp_force_N)
        if len(sine) != 2 or sine[0] - abs(sine[1]) < 0:
            raise ValueError(f'--sine={args.sine!r}: expected MEAN,AMP with MEAN - AMP >= 0')
    for mu in mus:
        try:
            full_model(params, mu, eta)
        except ValueError as exc:
            raise ValueError(f'--mu={mu!r}: {exc}') from None
    base = _law_base(args, eta) if args.controller is not None else None
    rows: list[dict[str, Any]] = []
    for mu in mus:
        for force in forces:
            try:
                b = settling_bound(params, mu, force, screw_efficiency=eta, rate_hz=args.rate)
                rows.append({'pad_mu': mu, 'demand_N': force,
                             'settling_bound_s': b.settling_time_s,
                             'hold_voltage_V': b.hold_voltage_V})
            except ValueError as exc:
                rows.append({'pad_mu': mu, 'demand_N': force, 'settling_bound_s': None,
                             'reason': str(exc)})
            if base is not None:
                _, _, m = law_against_bound(base, mu, force)
                rows[-1].update(law_settling_time_s=m['settling_time_s'],
                                law_to_bound=m['settling_to_bound'],
                                law_overshoot_pct=m['overshoot_pct'])
    sines: list[dict[str, Any]] = []
    if sine is not None:
        for mu in mus:
            sines.append({'pad_mu': mu, 'mean_N': sine[0], 'amplitude_N': sine[1],
                          'tracking_limit_hz': sine_tracking_limit(
                              params, mu, sine[0], sine[1], screw_efficiency=eta)})
    if args.json:
        print(json.dumps({'supply_V': params.supply_voltage_max_V, 'screw_efficiency': eta,
                          'rate_hz': args.rate, 'band': SETTLING_BAND,
                          'max_overshoot': MAX_OVERSHOOT, 'controller': args.controller,
                          'steps': rows, 'sines': sines}, indent=2))
        return 0
    print(f'time-optimal settling from rest (|u| <= {params.supply_voltage_max_V:g} V, '
          f'eta_p {eta:g}, {args.rate:g} Hz, +-{100 * SETTLING_BAND:g} % band, overshoot <= '
          f'{100 * MAX_OVERSHOOT:g} %, exact ZOH model, LP):')
    for r in rows:
        value = (f'{1000 * r["settling_bound_s"]:.0f} ms  (hold {r["hold_voltage_V"]:+.2f} V)'
                 if r['settling_bound_s'] is not None else r['reason'])
        if args.controller is not None:
            value += f'   {args.controller}: {_law_text(r)}'
        print(f'  mu_p {r["pad_mu"]:<5g} {r["demand_N"]:>8g} N   {value}')
    for r in sines:
        print(f'supply-limited sine tracking, mu_p {r["pad_mu"]:g}: {r["mean_N"]:g} +- '
              f'{r["amplitude_N"]:g} N up to {r["tracking_limit_hz"]:.2f} Hz')
    return 0


def _law_base(args: Any, eta: float) -> Any:
    """The RunSpec a law's steps start from; ValueError naming a bad law option."""
    from ewb_sim.spec import RunSpec, SpecError, validate
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f'--duration={args.duration!r}: must be a finite number > 0')
    try:
        return validate(RunSpec(controller=args.controller, reference=args.reference,
                                sliding_law=args.sliding_law, eta=eta, rate_hz=args.rate,
                                params_path=args.params, supply_limit_V=args.supply_limit,
                                duration_s=args.duration))
    except SpecError as exc:
        raise ValueError(str(exc)) from None


def _law_text(row: dict[str, Any]) -> str:
    settled = row['law_settling_time_s']
    if settled is None:
        return f'not settled (overshoot {row["law_overshoot_pct"]:.2f} %)'
    ratio = row['law_to_bound']
    return (f'{1000 * settled:.0f} ms' + (f' = {ratio:.2f}x' if ratio is not None else '')
            + f', overshoot {row["law_overshoot_pct"]:.2f} %')
