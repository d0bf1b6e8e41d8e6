"""A run's metrics in an engineer's terms: grouped, with units, criteria and warnings in words.

:func:`format_summary` turns the metrics of :func:`ewb_sim.metrics.compute_metrics` (and, when
given, the trace and the plant's parameters) into the text ``ewb-sim run`` prints: the scenario
on the first line; tracking, effort, estimation and the 12 V bound in groups; ``n/a (why)``
where a metric does not apply; pass/fail against :data:`CRITERIA`; and, in words, what is
physically alarming (a holding current the motor cannot carry, a run that diverged and why).
``metrics.json`` stays the machine-readable form. Plain Python and numpy: no rclpy.

Criteria (:data:`CRITERIA`) and where they come from:

* settling time <= 0.25 s: the paper's target settling time is 0.2-0.25 s (section 6);
* overshoot <= 1 %: the limit the project holds its laws to, and the 12 V time-optimal bound
  with them (:data:`ewb_sim.bound.MAX_OVERSHOOT`); the paper states none;
* |mu-hat - mu_p| at the end <= 0.02: the paper's steady-state estimation errors are
  0.0016-0.0046 with the design screw efficiency (Table 1) and 0.0013-0.0173 with +-10 % of it
  (Table 2; 0.0314 at mu_p 0.6 with eta_p 0.585), so 0.02 passes what the paper shows under a
  10 % model error.

The motor's continuous current (:func:`continuous_current`) is the drive's
``motor_current_limit_A`` when one is set; otherwise a thermal estimate, since the parameters
rate no current: at rest all the electrical power goes into the winding, ``P = i^2 R_M``, and
a winding may run :data:`WINDING_TEMPERATURE_RISE_K` above its surroundings (a 155 C class F
winding in a wheel well at up to 55 C) through :data:`WINDING_THERMAL_RESISTANCE_K_PER_W` (a
motor of k_M 0.02 N m/A bolted to the caliper), so it may shed 20 W: ``sqrt(20 W / 0.2 ohm)``
= 10 A with the nominal R_M.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from typing import Any

import numpy as np

from ewb_plant.params import EWBParams
from ewb_sim.bound import MAX_OVERSHOOT, hold_voltage
from ewb_sim.metrics import MU_RMS_FROM_S, SETTLING_BAND, STEADY_WINDOW, Trace
from ewb_sim.runner import DIVERGENCE_FACTOR
from ewb_sim.spec import RunSpec

__all__ = ['format_summary', 'scenario_line', 'Criterion', 'CRITERIA', 'continuous_current',
           'holding_current_A', 'WINDING_TEMPERATURE_RISE_K',
           'WINDING_THERMAL_RESISTANCE_K_PER_W']

#: Lines of the summary are at most this wide (a terminal's 99 columns, as the code's).
WIDTH = 99
#: Winding temperature rise allowed in continuous duty, K (class F, 155 C, at 55 C ambient).
WINDING_TEMPERATURE_RISE_K = 100.0
#: Thermal resistance from winding to ambient, K/W, of a motor this size bolted to the caliper.
WINDING_THERMAL_RESISTANCE_K_PER_W = 5.0

_SETTLING = f'settling time (+-{100 * SETTLING_BAND:g} % band)'
_LAWS = {'asmc': 'adaptive SMC (eq 45/50/69)', 'smc': 'SMC with fixed q (eq 44)',
         'full-smc': 'full-model SMC (eq 22)', 'pi': 'PI state feedback (the baseline)'}
#: The laws that estimate mu; the others report their design value mu_c as mu-hat.
_ESTIMATING = ('asmc',)


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A pass criterion on one metric: ``value <= limit`` (of ``|value|`` if ``absolute``)."""

    metric: str
    limit: float
    absolute: bool
    name: str        #: as printed, e.g. ``settling``
    unit: str        #: of the limit, e.g. ``' s'``
    source: str      #: where the limit comes from

    def passes(self, value: float) -> bool:
        return (abs(value) if self.absolute else value) <= self.limit

    @property
    def bound(self) -> str:
        return f'<= {self.limit:g}{self.unit}'

    @property
    def text(self) -> str:
        return f'{self.name} {self.bound}'


CRITERIA = (
    Criterion('settling_time_s', 0.25, False, 'settling', ' s', "the paper's target, section 6"),
    Criterion('overshoot_pct', 100.0 * MAX_OVERSHOOT, False, 'overshoot', ' %',
              "the project's limit for its laws and the 12 V bound"),
    Criterion('mu_error_final', 0.02, True, '|mu error|', '',
              "above the paper's errors under +-10 % screw efficiency, Table 2"),
)


def continuous_current(params: EWBParams) -> tuple[float, str]:
    """The motor current the corner can carry continuously, A, and where the figure comes from.

    The drive's ``motor_current_limit_A`` if set, else ``sqrt(dT / (R_th R_M))`` (module
    docstring).
    """
    if params.motor_current_limit_A > 0:
        return params.motor_current_limit_A, 'the drive limit motor_current_limit_A'
    watts = WINDING_TEMPERATURE_RISE_K / WINDING_THERMAL_RESISTANCE_K_PER_W
    amps = math.sqrt(watts / params.motor_resistance_ohm)
    return amps, (f'a thermal estimate: a {WINDING_TEMPERATURE_RISE_K:g} K winding rise over '
                  f'{WINDING_THERMAL_RESISTANCE_K_PER_W:g} K/W sheds {watts:g} W, '
                  f'sqrt({watts:g} W / R_M {params.motor_resistance_ohm:g} ohm)')


def holding_current_A(params: EWBParams, pad_mu: float, force_N: float,
                      screw_efficiency: float | None = None) -> float:
    """The motor current that holds ``force_N`` at rest, A: the full model's equilibrium
    voltage over R_M (at rest there is no back-EMF, eq 8). Negative above tan(alpha), where the
    wedge self-locks and the motor must pull it back."""
    return hold_voltage(params, pad_mu, force_N, screw_efficiency) / params.motor_resistance_ohm


def _force(force_N: float, sign: str = '') -> str:
    """A force as an engineer writes it: ``10.3 N``, ``29.8 kN``."""
    if abs(force_N) >= 1e3:
        return f'{force_N / 1e3:{sign}.1f} kN'
    return f'{force_N:{sign}.1f} N'


def _demand_text(profile: str) -> str:
    kind, _, args = profile.partition(':')
    if kind == 'step':
        try:
            values = [float(v) for v in args.split(',')]
        except ValueError:
            return f'demand {profile}'
        at = f' at {values[1]:g} s' if len(values) > 1 and values[1] else ''
        return f'demand {_force(values[0])} step{at}'
    return f'demand {profile}'


def scenario_line(spec: RunSpec) -> str:
    """The scenario in one line: law, reference, demand, plant, run and every override."""
    if spec.voltage_profile is not None:
        parts = [f'open loop, voltage {spec.voltage_profile}']
    else:
        parts = [_LAWS.get(spec.controller, spec.controller)]
        if spec.sliding_law != 'paper':
            parts.append(f'{spec.sliding_law} sliding law')
        parts += [f'{spec.reference} reference', _demand_text(spec.demand_profile)]
        if spec.estimator != 'taylor':
            parts.append(f'{spec.estimator} mu estimator')
    parts += [f'mu_p {spec.mu_profile}', f'eta_p {spec.eta:g}']
    if spec.plant_caliper_stiffness_N_m is not None:
        parts.append(f'K_C,p {spec.plant_caliper_stiffness_N_m:g} N/m')
    if spec.supply_limit_V is not None:
        parts.append(f'supply {spec.supply_limit_V:g} V')
    parts += [f'{k}={v}' for k, v in spec.param_overrides]
    if spec.params_path is not None:
        parts.append(f'params {spec.params_path}')
    parts.append(f'{spec.duration_s:g} s at {spec.rate_hz:g} Hz')
    return ', '.join(parts)


@dataclasses.dataclass(frozen=True)
class _Run:
    """What the wording needs beyond the metrics, from the trace and the parameters."""

    metrics: dict[str, Any]
    spec: RunSpec | None
    trace: Trace | None
    params: EWBParams | None

    @property
    def open_loop(self) -> bool:
        if self.spec is not None and self.spec.voltage_profile is not None:
            return True
        return self.trace is not None and not np.isfinite(self.trace.demand_N).any()

    @property
    def final_demand_N(self) -> float | None:
        if self.trace is None or not len(self.trace.t):
            return None
        return float(self.trace.demand_N[-1])

    def demand_start_s(self) -> float:
        """The last sample at the initial demand before it moved (0 for a step at t = 0)."""
        if self.trace is None:
            return 0.0
        d = self.trace.demand_N
        moved = np.flatnonzero(d != d[0])
        return float(self.trace.t[moved[0] - 1]) if len(moved) and moved[0] > 0 else 0.0

    def no_step_why(self) -> str | None:
        """Why settling and overshoot do not apply (None: the demand is a step or a ramp to a
        level it then holds)."""
        if self.open_loop:
            return 'open loop: no demand'
        hz = self.metrics.get('demand_frequency_hz')
        if hz is not None:
            return f'no step demand: the demand repeats at {hz:.3g} Hz'
        if self.trace is not None and len(self.trace.t) > 1:
            step = np.diff(self.trace.demand_N)
            if (step > 0).any() and (step < 0).any():
                return 'no step demand: the demand moves up and down'
        return None

    def diverged_at(self) -> str:
        if self.trace is not None and len(self.trace.t):
            return (f'|F_N| passed {DIVERGENCE_FACTOR:g}x the demand at '
                    f't = {self.trace.t[-1]:.3f} s')
        return f'|F_N| passed {DIVERGENCE_FACTOR:g}x the demand'

    def tail(self) -> slice:
        n = len(self.trace.t) if self.trace is not None else 0
        return slice(max(0, n - max(1, int(round(STEADY_WINDOW * n)))), n)

    def held_current_A(self) -> float | None:
        """Mean motor current over the steady-state window, once settled on a held demand."""
        if self.trace is None or self.no_step_why() or self.metrics.get('settling_time_s') is None:
            return None
        return float(np.mean(self.trace.current_A[self.tail()]))


def _fmt(value: float | None, spec: str, unit: str = '') -> str:
    return 'n/a' if value is None else f'{value:{spec}}{" " + unit if unit else ""}'


def _wrapped(first: str, rest: str, text: str) -> list[str]:
    return textwrap.wrap(text, WIDTH, initial_indent=first, subsequent_indent=rest,
                         break_on_hyphens=False)


def format_summary(metrics: dict[str, Any], scenario: RunSpec | str,
                   trace: Trace | None = None, params: EWBParams | None = None) -> str:
    """The run's metrics as an engineer reads them (several lines, no trailing newline).

    Parameters
    ----------
    metrics : dict
        :func:`ewb_sim.metrics.compute_metrics` of the run (the keys of ``metrics.json``).
    scenario : RunSpec or str
        The scenario (its :func:`scenario_line` opens the text), or a line that names it.
    trace : Trace, optional
        The run's trace: for the motor current, the demand's shape and the divergence.
    params : EWBParams, optional
        The plant's parameters (default: the scenario's, ``RunSpec.plant_params``); without
        them the holding and continuous currents are not judged.
    """
    spec = scenario if isinstance(scenario, RunSpec) else None
    if params is None and spec is not None:
        params = spec.plant_params()
    run = _Run(metrics, spec, trace, params)
    lines = _wrapped('scenario: ', '  ',
                     scenario_line(spec) if spec is not None else str(scenario))
    width = 30

    def row(label: str, value: str, verdict: str = '') -> None:
        lines.extend(_wrapped(f'  {label:<{width}} ', ' ' * (width + 3),
                              value + (f'   {verdict}' if verdict else '')))

    verdicts: list[bool] = []

    def judged(metric: str, value: float | None) -> str:
        """pass/FAIL against the metric's criterion (None, a metric that is null: FAIL)."""
        criterion = next(c for c in CRITERIA if c.metric == metric)
        ok = value is not None and criterion.passes(value)
        verdicts.append(ok)
        return f'{"pass" if ok else "FAIL"} ({criterion.bound})'

    m = metrics
    diverged = bool(m.get('diverged'))
    no_step = run.no_step_why()
    # -- tracking
    lines.append('tracking')
    if no_step:
        row(_SETTLING, f'n/a ({no_step})')
        row('overshoot', f'n/a ({no_step})')
        row('steady-state error', f'n/a ({no_step})')
    else:
        settling = m.get('settling_time_s')
        start = run.demand_start_s()
        if settling is None:
            end = f' at t = {trace.t[-1]:.3f} s' if trace is not None and len(trace.t) else ''
            why = (f'diverged{end}' if diverged else
                   'never settled: still outside the band at the end')
            row(_SETTLING, f'n/a ({why})',
                judged('settling_time_s', None))
        else:
            after = settling - start if settling > start else 0.0
            text = f'{settling:.3f} s' + (f' ({after:.3f} s after the demand moved at '
                                          f'{start:.3f} s)' if start > 0 else '')
            row(_SETTLING, text, judged('settling_time_s', after))
        overshoot = m.get('overshoot_pct')
        row('overshoot', _fmt(overshoot, '.2f', '%'),
            judged('overshoot_pct', overshoot))
        sse = m.get('steady_state_error_N')
        if diverged or sse is None:
            row('steady-state error', f'n/a ({"diverged" if diverged else "not finite"})')
        else:
            demand = run.final_demand_N
            share = f' = {100.0 * sse / abs(demand):+.2f} % of the demand' if demand else ''
            row('steady-state error', f'{_force(sse, "+")}{share} (mean over the last '
                f'{100 * STEADY_WINDOW:g} %)')
    if m.get('tracking_rms_error_N') is None:
        row('tracking error, 2nd half', 'n/a (' + ('open loop: no demand' if run.open_loop
                                                   else 'the clamp force is not finite') + ')')
    else:
        row('tracking error, 2nd half', f'RMS {_force(m["tracking_rms_error_N"])}, '
            f'peak {_force(m["tracking_peak_error_N"])}')
    if m.get('demand_frequency_hz') is None:
        row('periodic tracking', 'n/a (' + ('open loop: no demand' if run.open_loop
                                            else 'the demand does not repeat') + ')')
    else:
        row('periodic tracking', f'{m["demand_frequency_hz"]:.3g} Hz: amplitude ratio '
            f'{m["amplitude_ratio"]:.3f}, phase lag {m["phase_lag_deg"]:.1f} deg')

    # -- effort
    lines.append('effort')
    u_max = params.supply_voltage_max_V if params is not None else None
    peak_u = m.get('max_abs_voltage_V')
    if peak_u is not None and u_max:
        at_bound = ', at the bound' if peak_u >= u_max * (1 - 1e-9) else ''
        row('peak voltage', f'{peak_u:.2f} V of the {u_max:g} V supply '
            f'({100 * peak_u / u_max:.0f} %{at_bound})')
    else:
        row('peak voltage', _fmt(peak_u, '.2f', 'V'))
    energy = m.get('input_energy_J')
    regen = ' (net energy returned: the load drove the motor)' if energy and energy < 0 else ''
    row('input energy', _fmt(energy, '.1f', 'J') + regen)
    if trace is None or not np.isfinite(trace.current_A).any():
        why = 'no trace given' if trace is None else 'the current is not finite'
        row('peak current', f'n/a ({why})')
        row('holding current', f'n/a ({why})')
        held = None
    else:
        k = int(np.nanargmax(np.abs(trace.current_A)))
        row('peak current', f'{trace.current_A[k]:+.1f} A at t = {trace.t[k]:.3f} s')
        held = run.held_current_A()
        if held is None:
            why = (no_step or ('diverged' if diverged else 'never settled'))
            row('holding current', f'n/a ({why})')
        else:
            row('holding current', f'{held:+.1f} A (mean over the last '
                f'{100 * STEADY_WINDOW:g} %)')

    # -- estimation
    lines.append('estimation')
    law = spec.controller if spec is not None else None
    if run.open_loop or (law is not None and law not in _ESTIMATING):
        why = ('open loop: no law' if run.open_loop else
               f'{law} does not estimate mu: mu-hat is its design value'
               + (f' {m["mu_hat_final"]:g}' if m.get('mu_hat_final') is not None else ''))
        row('mu estimate', f'n/a ({why})')
    else:
        row('mu-hat final', f'{_fmt(m.get("mu_hat_final"), ".4f")} '
            f'(mu_p {_fmt(m.get("mu_true_final"), ".4g")})')
        err = m.get('mu_error_final')
        row('mu error final', _fmt(err, '+.4f'), judged('mu_error_final', err))
        rms = m.get('mu_rms_error')
        if rms is None:
            t_end = float(trace.t[-1]) if trace is not None and len(trace.t) else None
            if t_end is not None and t_end < MU_RMS_FROM_S:
                why = (f'{"diverged" if diverged else "the run ends"} at {t_end:.3f} s, before '
                       f't = {MU_RMS_FROM_S:g} s')
            else:
                why = 'diverged' if diverged else 'not finite'
            row(f'mu RMS error (t >= {MU_RMS_FROM_S:g} s)', f'n/a ({why})')
        else:
            row(f'mu RMS error (t >= {MU_RMS_FROM_S:g} s)', f'{rms:.4f}')

    # -- the 12 V bound
    lines.append(f'against the {u_max:g} V bound' if u_max else 'against the supply bound')
    bound = m.get('settling_bound_s')
    if bound is None:
        row('time-optimal settling', 'n/a (computed for a step at t = 0 with a constant mu_p '
            'only)')
    else:
        ratio = m.get('settling_to_bound')
        row('time-optimal settling', f'{bound:.3f} s; this run '
            + (f'{ratio:.2f}x it' if ratio is not None else 'never settled'))

    met = sum(verdicts)
    lines.append(f'verdict: {"pass" if met == len(verdicts) else "FAIL"} ({met} of '
                 f'{len(verdicts)} criteria met)' if verdicts else
                 'verdict: n/a (no criterion applies)')
    lines += _wrapped('criteria: ', '  ', '; '.join(f'{c.text} ({c.source})' for c in CRITERIA))
    warnings = _warnings(run, held)
    if warnings:
        lines.append('warnings')
        for w in warnings:
            lines += _wrapped('  ! ', '    ', w)
    return '\n'.join(lines)


def _plant_mu(run: _Run) -> float | None:
    mu = run.metrics.get('mu_true_final')
    if mu is None or run.trace is None or not np.all(run.trace.mu_true == mu):
        return None            # a time-varying mu_p: no single holding current
    return float(mu)


def _warnings(run: _Run, held: float | None) -> list[str]:
    """The physically alarming, in words."""
    out: list[str] = []
    params, trace, m = run.params, run.trace, run.metrics
    diverged = bool(m.get('diverged')) and trace is not None and len(trace.t) > 0
    if params is None:
        if m.get('diverged'):
            out.append(f'DIVERGED: {run.diverged_at()}.')
        return out
    tan_a = params.tan_alpha
    mu = _plant_mu(run)
    locking = (f'above tan(alpha) = {tan_a:.3f} the wedge self-locks and the motor must pull it '
               'back')
    amps, source = continuous_current(params)
    if held is not None and abs(held) > amps:
        out.append(
            f'holding {_force(run.final_demand_N or 0.0)} draws {held:+.1f} A, '
            f'{abs(held) / amps:.1f}x the {amps:.1f} A the motor can carry continuously '
            f'({source}): {held ** 2 * params.motor_resistance_ohm:.0f} W in the winding. '
            'Sustained, it overheats the motor: a current for a short stop, not for holding'
            + (f'; negative because at mu_p {mu:g} {locking}.' if mu is not None and mu > tan_a
               and held < 0 else '.'))
    if diverged:
        assert trace is not None
        k = int(np.nanargmax(np.abs(trace.current_A)))
        peak_f = float(np.nanmax(trace.clamp_force_N))
        text = (f'DIVERGED: the clamp force ran away to {_force(peak_f)} at '
                f't = {trace.t[-1]:.3f} s (demand {_force(float(np.nanmax(trace.demand_N)))}) '
                f'with {trace.current_A[k]:+.1f} A in the motor')
        if peak_f > params.max_clamp_force_N:
            text += (f'; above max_clamp_force_N {_force(params.max_clamp_force_N)}, the force '
                     'no single fault may exceed')
        out.append(text + '.')
    demand = run.final_demand_N
    limit = params.motor_current_limit_A
    if (limit > 0 and mu is not None and demand and not run.no_step_why()
            and m.get('settling_time_s') is None):
        need = holding_current_A(params, mu, demand, run.spec.eta if run.spec else None)
        if abs(need) > limit:
            most = demand * limit / abs(need)     # the holding current is linear in the force
            text = (f'motor_current_limit_A = {limit:g} A cannot hold the wedge: holding '
                    f'{_force(demand)} at mu_p {mu:g} needs {need:+.1f} A'
                    + (f' ({locking})' if mu > tan_a else '')
                    + f', and {limit:g} A holds at most {_force(most)}')
            if diverged and mu > tan_a:
                assert trace is not None
                k = int(np.nanargmax(np.abs(trace.current_A)))
                omega = float(trace.motor_rate_rad_s[k])
                emf = params.motor_torque_constant_N_m_A * omega
                text += (f'. To keep |i| <= {limit:g} A the drive weakened the pull-back and '
                         f'the wedge drove itself in: at {omega:.0f} rad/s the back-EMF '
                         f'{emf:.1f} V of the motor exceeds the '
                         f'{params.supply_voltage_max_V:g} V supply, so '
                         f'{trace.current_A[k]:+.1f} A flowed whatever the limit')
            out.append(text + f'. Raise the limit above {abs(need):.1f} A or demand at most '
                       f'{_force(most)}.')
    if diverged and mu is not None and mu > tan_a:
        assert trace is not None
        # The holding voltage is linear in the force: beyond this no supply voltage holds it.
        eta = run.spec.eta if run.spec is not None else None
        ponr = params.supply_voltage_max_V / abs(hold_voltage(params, mu, 1.0, eta))
        if float(np.nanmax(trace.clamp_force_N)) > ponr:
            out.append(f'past {_force(ponr)} at mu_p {mu:g} even -{params.supply_voltage_max_V:g}'
                       ' V cannot hold the self-locking wedge (the point of no return): it can '
                       'only run on.')
    law = run.spec.controller if run.spec is not None else None
    mu_hat = m.get('mu_hat_final')
    if law in _ESTIMATING and mu_hat is not None:
        from ewb_controller.asmc import SMCConfig
        cfg = SMCConfig()
        for name, bound in (('pad_mu_max', cfg.pad_mu_max), ('pad_mu_min', cfg.pad_mu_min)):
            if math.isclose(mu_hat, bound, abs_tol=1e-9):
                out.append(f'mu-hat ended at its bound {name} = {bound:g}: the estimate is '
                           'pinned, not converged.')
    return out
