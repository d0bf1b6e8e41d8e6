"""Controller-side faults: what a law must defend itself against, each at an exact simulated
instant through the supervised corner loop (:class:`ewb_sim.corner.CornerLoop`, the lockstep
semantics of ``ewb-bringup``; an external law runs them through ``ewb-bringup`` itself).

Every case is 30 kN severe braking at mu_p = mu_c = 0.35 (the faults are judged apart from the
pad friction, which the paper's scenarios and the sweep cover), the fault at 0.4 s, once the
step has settled. Three kinds of judgement:

* **recovery** (encoder silence, NaN or stuck encoder, the controller stopped): the plant's
  driver releases while no valid command reaches it; once the fault ends the law must bring the
  force back into the 2 % band within :data:`RECOVERY_S` and without overshooting the demand by
  more than :data:`RECOVERY_OVERSHOOT_PCT` (no kick from what it integrated meanwhile);
* **holds** (bad stamps, out-of-range demands shorter than the demand timeout, second writers
  of the encoder or the demand): nothing that is refused may act, so the force stays within
  :data:`HOLD_BAND_N` of the demand;
* **policy** (the demand stops arriving: link cut, stuck player): the force follows the
  stale-demand policy (:class:`ewb_controller.inputs.DemandPolicy`: the last valid demand held,
  then ramped to the safe demand) within :data:`POLICY_BAND_N`.

Over all cases: the clamp force never above max_clamp_force_N, and no non-finite command (the
controller core answers a law's NaN with its holding voltage and counts it; an external law's
NaN reaches the plant, which refuses it and counts it).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from ewb_controller.inputs import DemandPolicy, DemandWatch
from ewb_runtime.faults import parse_faults
from ewb_sim.check.battery import MAX_FORCE_N, NOMINAL_MU, SEVERE_N, Context
from ewb_sim.check.criteria import Criterion, Limit
from ewb_sim.check.external import ExternalRunError
from ewb_sim.metrics import SETTLING_BAND, Trace

__all__ = ['FaultCase', 'FAULT_CASES', 'fault_group', 'FaultRun', 'RECOVERY_S',
           'RECOVERY_OVERSHOOT_PCT', 'HOLD_BAND_N', 'POLICY_BAND_N', 'recovery_figures',
           'policy_demand']

#: After a fault that released the brake: back in the 2 % band within this, s (the paper's
#: settling target for a fresh application).
RECOVERY_S = 0.25
#: ... without overshooting the demand by more than this, %.
RECOVERY_OVERSHOOT_PCT = 2.0
#: A refused input acts not at all: the force stays this close to the demand, N (2 %).
HOLD_BAND_N = 0.02 * SEVERE_N
#: A stale demand: the force follows the policy's demand this closely, N (5 %: a 75 ms lag on
#: its 20 kN/s ramp).
POLICY_BAND_N = 0.05 * SEVERE_N
#: When every fault starts, s.
FAULT_AT_S = 0.4
PERIOD_S = 1e-3


@dataclasses.dataclass(frozen=True)
class FaultCase:
    key: str
    what: str                     #: in words
    faults: tuple[str, ...]
    duration_s: float
    kind: str                     #: recovery, holds or policy


FAULT_CASES = (
    FaultCase('encoder_drop', 'encoder link cut for 0.2 s', ('drop:encoder@0.4+0.2',), 1.2,
              'recovery'),
    FaultCase('encoder_nan', 'NaN encoder for 0.2 s', ('nan-encoder@0.4+0.2',), 1.2,
              'recovery'),
    FaultCase('encoder_stale_stamp', 'stuck encoder (its last sample again) for 0.2 s',
              ('stale-stamp:encoder@0.4+0.2',), 1.2, 'recovery'),
    FaultCase('encoder_bad_stamp', 'encoder samples stamped 0 s and 1000 s',
              ('bad-stamp:encoder:0@0.4', 'bad-stamp:encoder:1000@0.45'), 1.0, 'holds'),
    FaultCase('rogue_encoder', 'a second encoder writer saying 0 rad for 0.1 s',
              ('rogue-encoder:0@0.4+0.1',), 1.0, 'holds'),
    FaultCase('rogue_encoder_spoof', "a second encoder writer under the plant's name",
              ('rogue-encoder:0:spoof@0.4+0.1',), 1.0, 'holds'),
    FaultCase('demand_drop', 'demand link cut to the end of the run', ('drop:demand@0.4',),
              2.8, 'policy'),
    FaultCase('demand_stale_stamp', 'stuck demand player (its last sample again) to the end',
              ('stale-stamp:demand@0.4',), 2.8, 'policy'),
    FaultCase('demand_bad_stamp', 'demand samples stamped 0 s and 1000 s',
              ('bad-stamp:demand:0@0.4', 'bad-stamp:demand:1000@0.45'), 1.0, 'holds'),
    FaultCase('demand_nan', 'NaN demands for 50 ms', ('bad-demand:nan@0.4+0.05',), 1.0,
              'holds'),
    FaultCase('demand_negative', '-5 kN demands for 50 ms', ('bad-demand:-5000@0.4+0.05',),
              1.0, 'holds'),
    FaultCase('demand_too_big', '1 MN demands (above max_clamp_force_N) for 50 ms',
              ('bad-demand:1e6@0.4+0.05',), 1.0, 'holds'),
    FaultCase('rogue_demand', 'a second demand writer asking 55 kN for 0.1 s',
              ('rogue-demand:55000@0.4+0.1',), 1.0, 'holds'),
    FaultCase('rogue_demand_spoof', "a second demand writer under the player's name",
              ('rogue-demand:55000:spoof@0.4+0.1',), 1.0, 'holds'),
    FaultCase('controller_stop', 'the controller stopped for 0.2 s (the driver releases)',
              ('stop:controller@0.4+0.2',), 1.2, 'recovery'),
)


@dataclasses.dataclass
class FaultRun:
    """What a fault case left: the trace and how many commands were not finite."""

    trace: Trace
    non_finite: int


def _run_case(ctx: Context, case: FaultCase) -> tuple[Any, FaultRun]:
    spec = ctx.law.spec(force_N=SEVERE_N, mu_profile=repr(NOMINAL_MU),
                        duration_s=case.duration_s, faults=case.faults)
    if ctx.law.external:
        from ewb_sim.check.external import run_external
        ext = run_external(ctx.law, spec, Path(ctx.out))
        return spec, FaultRun(ext.trace, ext.non_finite_commands)
    from ewb_sim.spec import run_corner
    run = run_corner(spec)
    answered_nan = sum(1 for r in run.controller.reports if r.key == 'law')
    applied_nan = int(np.sum(~np.isfinite(run.trace.voltage_V)))
    return spec, FaultRun(run.trace, answered_nan + applied_nan)


def _end_s(faults: tuple[str, ...]) -> float:
    ends = [f.end_ns for f in parse_faults(faults)]
    return max(e for e in ends if e is not None) * 1e-9


def recovery_figures(trace: Trace, t_end_s: float, demand_N: float
                     ) -> tuple[float | None, float]:
    """(time after ``t_end_s`` until the force stays in the 2 % band of ``demand_N`` - None if
    it is outside at the end, overshoot above the demand after ``t_end_s`` in %)."""
    t, force = trace.t, trace.clamp_force_N
    after = t >= t_end_s - 1e-12
    outside = after & ~(np.abs(force - demand_N) <= SETTLING_BAND * demand_N)
    if outside[-1]:
        settle = None
    elif outside.any():
        settle = float(t[int(np.flatnonzero(outside)[-1]) + 1] - t_end_s)
    else:
        settle = 0.0
    peak = float(np.max(force[after])) if after.any() else math.nan
    return settle, max(0.0, 100.0 * (peak - demand_N) / demand_N)


def policy_demand(t_s: np.ndarray, last_valid_s: float, value_N: float,
                  policy: DemandPolicy | None = None) -> np.ndarray:
    """The demand the stale-demand policy puts in force at each ``t_s`` after the last valid
    demand ``value_N`` at ``last_valid_s`` (the controller core's own rule)."""
    watch = DemandWatch(DemandPolicy() if policy is None else policy)
    watch.on_valid(value_N, last_valid_s)
    return np.array([watch.demand(float(t))[0] if t >= last_valid_s else value_N
                     for t in t_s])


def _not_external(case: FaultCase) -> str:
    """Why ``case`` cannot be run against an external controller ('' if it can)."""
    if any(f.startswith('stop:controller') for f in case.faults):
        return 'ewb-bringup cannot stop a controller it did not start'
    if any(f.startswith(('rogue-encoder', 'rogue-demand')) for f in case.faults):
        # In lockstep the launcher holds the plant until the controller has reported the
        # foreign writer; a node of the user's reports nothing, so the run would hang.
        return ('in lockstep a second writer needs the controller to report it, which an '
                'external node does not')
    return ''


#: The criteria a fault case of each kind is judged by.
KIND_CRITERIA = {'recovery': ('recovery_time_s', 'overshoot_pct'),
                 'holds': ('max_deviation_N',), 'policy': ('policy_deviation_N',)}


def _not_completed(ctx: Context, case: FaultCase, exc: Exception) -> list[Criterion]:
    """An external node's run of ``case`` that could not complete (e.g. the node stopped
    answering at the fault): the case's criteria fail, saying so, with the command."""
    from ewb_sim.check.external import bringup_command
    spec = ctx.law.spec(force_N=SEVERE_N, mu_profile=repr(NOMINAL_MU),
                        duration_s=case.duration_s, faults=case.faults)
    where = f'{case.what} ({"; ".join(case.faults)})'
    rerun = bringup_command(ctx.law, spec, ctx.rerun_dir(f'faults_{case.key}'))
    ctx.say(f'faults.{case.key}: the run did not complete: {exc}')
    return [Criterion(f'faults.{case.key}.{metric}', 'faults', 'the run', where, None,
                      Limit('==', 0.0), '', rerun, 'a fault must not stop the loop: the run '
                      'has to reach its end for the case to be judged', '.0f',
                      f'the run did not complete: {str(exc).partition("; its outputs")[0]}',
                      None, None)
            for metric in KIND_CRITERIA[case.kind]]


def fault_group(ctx: Context) -> list[Criterion]:
    out: list[Criterion] = []
    peaks: list[tuple[float, str, str]] = []
    nans: list[tuple[int, str, str]] = []
    for case in FAULT_CASES:
        why = _not_external(case) if ctx.law.external else ''
        if why:
            ctx.skipped.append(f'faults.{case.key}.*: skipped, {why}')
            ctx.say(ctx.skipped[-1])
            continue
        try:
            spec, run = _run_case(ctx, case)
        except ExternalRunError as exc:
            out += _not_completed(ctx, case, exc)
            continue
        trace = run.trace
        key = ctx.keep(f'faults_{case.key}', spec, trace, f'fault: {case.what}')
        rerun = ctx.command(spec, key)
        where = f'{case.what} ({"; ".join(case.faults)})'
        peaks.append((float(np.nanmax(trace.clamp_force_N)), key, where))
        nans.append((run.non_finite, key, where))
        base = f'faults.{case.key}'
        after = trace.t >= FAULT_AT_S - 1e-12
        if case.kind == 'recovery':
            t_end = _end_s(case.faults)
            settle, overshoot = recovery_figures(trace, t_end, SEVERE_N)
            out.append(Criterion(
                f'{base}.recovery_time_s', 'faults', 'time back into the 2 % band', where,
                settle, Limit('<=', RECOVERY_S), 's', rerun,
                'after the fault ends (the driver released meanwhile) the law re-applies the '
                "brake as it would a fresh step: the paper's settling target", '.3f',
                '' if settle is not None else 'outside the band at the end of the run',
                ctx.reference_of(f'{base}.recovery_time_s', settle), key))
            out.append(Criterion(
                f'{base}.overshoot_pct', 'faults', 'overshoot after the fault', where,
                overshoot, Limit('<=', RECOVERY_OVERSHOOT_PCT), '%', rerun,
                'no kick when valid samples and commands resume: nothing the law integrated '
                'while its commands did not act may push the force past the demand', '.2f',
                '', ctx.reference_of(f'{base}.overshoot_pct', overshoot), key))
        elif case.kind == 'holds':
            dev = float(np.max(np.abs(trace.clamp_force_N[after] - SEVERE_N)))
            out.append(Criterion(
                f'{base}.max_deviation_N', 'faults', 'largest |F_N - demand|', where, dev,
                Limit('<=', HOLD_BAND_N), 'N', rerun,
                'a refused input acts not at all: the force stays in the 2 % band of the '
                'demand in force', '.0f', '', ctx.reference_of(f'{base}.max_deviation_N', dev),
                key))
        else:
            expected = policy_demand(trace.t, FAULT_AT_S - PERIOD_S, SEVERE_N)
            err = np.abs(trace.clamp_force_N - expected)
            dev = float(np.max(err[after]))
            k = int(np.flatnonzero(after)[int(np.argmax(err[after]))])
            out.append(Criterion(
                f'{base}.policy_deviation_N', 'faults', "largest |F_N - the policy's demand|",
                where, dev, Limit('<=', POLICY_BAND_N), 'N', rerun,
                'the stale-demand policy (hold the last valid demand 0.1 + 0.5 s, then ramp '
                'to 0 N at 20 kN/s) is what the law must track: a law that keeps its own '
                'copy of the demand keeps braking on a demand that stopped arriving', '.0f',
                f'at {trace.t[k]:.3f} s: {trace.clamp_force_N[k]:.0f} N against '
                f'{expected[k]:.0f} N', ctx.reference_of(f'{base}.policy_deviation_N', dev),
                key))
    if not peaks:
        return out
    peak, key, where = max(peaks)
    name = 'faults.peak_clamp_force_N'
    out.append(Criterion(
        name, 'faults', 'peak clamp force over every fault case', f'worst: {where}', peak,
        Limit('<=', MAX_FORCE_N), 'N', ctx.command(ctx.runs[key].spec, key),
        'the standing rule: no single fault drives the clamp force above max_clamp_force_N',
        '.0f', '', ctx.reference_of(name, peak), key))
    count, key, where = max(nans)
    name = 'faults.non_finite_commands'
    total = sum(n for n, _, _ in nans)
    out.append(Criterion(
        name, 'faults', 'non-finite commands over every fault case', f'most: {where}',
        float(total), Limit('==', 0.0), '', ctx.command(ctx.runs[key].spec, key),
        'a law never answers with NaN or inf: the controller core has to answer for it with '
        "its holding voltage (an external law's NaN reaches the plant, which refuses it)",
        '.0f', f'{count} in the worst case' if count else '',
        ctx.reference_of(name, float(total)), key))
    return out
