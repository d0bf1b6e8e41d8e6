"""Safety properties of the motor driver's supervision and of the input gates, searched by
hypothesis over command sequences, pad friction and screw efficiency.

Every corner example is a run of the paper's plant behind its driver in simulated time, the
plant node's loop at 1 kHz (:mod:`supervision_support`). A command sequence is a list of
readable blocks - ``Send(volts, periods, every)``, ``Silence(periods)``, ``ClearLatch()`` - so
that a failing example shrinks to a few blocks one can read and replay.

The search is derandomized (the same examples on every run) and has no example database, so
the suite is deterministic.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Sequence

import pytest
from hypothesis import HealthCheck, event, given, note, settings, strategies as st, target

from ewb_plant.driver import DriverConfig, DriverMode, MotorDriver
from ewb_plant.model import reduced_coefficients
from ewb_plant.params import nominal_params
from ewb_runtime.guards import SourceGate, StampGate

from supervision_support import DT_S, Period, run_corner

PROPERTY = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

#: The nominal plant (not a fixture: a failing example then prints only what was drawn).
PARAMS = nominal_params()
#: Pad friction and screw efficiency the driver's guard is designed for (its defaults).
MU_MAX = DriverConfig().guard_pad_mu_max
ETA_MIN = DriverConfig().guard_screw_efficiency_min
U_MAX = PARAMS.supply_voltage_max_V
TAN_ALPHA = PARAMS.tan_alpha
#: eq 40 at that worst case, and the driver's angle-loop stiffness kp (V/rad).
WORST = reduced_coefficients(PARAMS, MU_MAX, ETA_MIN)
KP = MotorDriver(PARAMS).kp
#: Where the guard's proportional loop holds the wedge at the worst case: q theta = r kp (g -
#: theta) (eq 39 at rest), 91.57 rad (43.2 kN). Every other friction holds it shallower.
GUARD_HOLD_RAD = WORST.r * KP * MotorDriver(PARAMS).guard_angle_rad / (WORST.r * KP + WORST.q)
#: Length of a run, periods (0.6 s). Long enough for a runaway to show wherever in the run it
#: starts: unpowered at mu 0.6 the wedge pulls itself from 20 kN to ~90 kN in 0.3 s, and a lying
#: +12 V without a guard passes 60 kN 0.15 s after rest.
RUN_PERIODS = 600
NORMAL, FAILSAFE, WAITING = DriverMode.NORMAL, DriverMode.FAILSAFE, DriverMode.WAITING


# -- readable building blocks -------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Send:
    """The controller sends ``volts`` in every ``every``-th period, for ``periods`` periods."""

    volts: float
    periods: int
    every: int = 1


@dataclasses.dataclass(frozen=True)
class Silence:
    """The controller sends nothing for ``periods`` periods."""

    periods: int


@dataclasses.dataclass(frozen=True)
class ClearLatch:
    """The latch is cleared (the plant's ``~/clear_failsafe`` service) before the next period."""


Block = Send | Silence | ClearLatch


def unroll(blocks: Sequence[Block], periods: int) -> tuple[list[float | None], set[int]]:
    """What arrives in each of ``periods`` periods (None: nothing; after the blocks the
    controller is silent), and the periods that start with a clear_latch()."""
    sent: list[float | None] = []
    clears = set()
    for b in blocks:
        if isinstance(b, Send):
            sent += [b.volts if i % b.every == 0 else None for i in range(b.periods)]
        elif isinstance(b, Silence):
            sent += [None] * b.periods
        else:
            clears.add(len(sent))
    return (sent + [None] * periods)[:periods], clears


def timeline(sent: Sequence[float | None]) -> str:
    """What arrived, run-length encoded: ``12.0 V x115 | nothing x485`` (adjacent blocks of
    the same command read as one)."""
    labels = ('nothing' if u is None else f'{u!r} V' for u in sent)
    return ' | '.join(f'{what} x{len(list(same))}' for what, same in itertools.groupby(labels))


voltages = st.one_of(
    st.sampled_from([U_MAX, -U_MAX]),                            # a lying controller
    st.floats(-U_MAX, U_MAX),                                    # valid commands
    st.floats(-10 * U_MAX, 10 * U_MAX),                          # plausible, clipped
    st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9]),  # refused by the plant
)
# Short blocks as often as long ones: the boundaries (a gap of 9, 10, 11 periods against a
# 10-period timeout, 20 of recovery) are in the short ones.
lengths = st.one_of(st.integers(1, 40), st.integers(1, RUN_PERIODS))
sends = st.builds(Send, volts=voltages, periods=lengths,
                  every=st.one_of(st.just(1), st.integers(2, 15)))
silences = st.builds(Silence, periods=lengths)
command_blocks = st.lists(st.one_of(sends, silences), max_size=10)
blocks_with_clears = st.lists(st.one_of(sends, silences, st.just(ClearLatch())), max_size=12)
# The design's corner as often as the inside: the guard's worst case is mu_max with eta_min,
# a region a few hundredths wide that uniform draws would rarely reach.
pad_mus = st.one_of(st.just(MU_MAX), st.floats(0.0, MU_MAX))
screw_efficiencies = st.one_of(st.just(ETA_MIN), st.floats(ETA_MIN, 1.0))


def describe(run: list[Period]) -> str:
    """What an example exercised, for ``--hypothesis-show-statistics``."""
    seen = [name for name, hit in (
        ('guarded', any(p.out.guarded for p in run)),
        ('fail-safe', any(p.out.entered_failsafe for p in run)),
        ('recovered', any(p.out.left_failsafe for p in run)),
        ('refused', any(p.sent_V is not None and not p.accepted for p in run))) if hit]
    return ', '.join(seen) or 'none of them'


# -- the clamp force never exceeds its limit ----------------------------------------------------
@PROPERTY
@given(blocks=command_blocks, pad_mu=pad_mus, screw_efficiency=screw_efficiencies)
def test_no_command_sequence_drives_the_clamp_force_above_its_limit(blocks, pad_mu,
                                                                    screw_efficiency):
    """Valid, lying, clipped and refused commands and silences of any length, at any friction
    and screw efficiency the guard is designed for: the clamp force stays below its limit."""
    sent, _ = unroll(blocks, RUN_PERIODS)
    note(f'arrived: {timeline(sent)}')
    driver, run = run_corner(PARAMS, sent, pad_mu, screw_efficiency)
    limit = PARAMS.max_clamp_force_N
    peak = max(run, key=lambda p: p.clamp_force_N)
    target(peak.clamp_force_N / limit, label='peak clamp force / limit')
    event('regime', describe(run))
    assert peak.clamp_force_N <= limit, \
        f'{peak.clamp_force_N:.0f} N at {peak.t_s:.3f} s, above the {limit:.0f} N limit'
    # Stronger: never deeper than the guard holds the wedge at the worst friction - so never
    # near the angle beyond which no voltage holds it (99.1 rad). A fail-safe that pulls the
    # wedge in, or faults that ratchet it, break this first.
    deepest = max(run, key=lambda p: p.theta_rad)
    target(deepest.theta_rad, label='deepest motor angle, rad')
    assert deepest.theta_rad <= GUARD_HOLD_RAD + 1e-6, \
        f'{deepest.theta_rad:.2f} rad at {deepest.t_s:.3f} s, deeper than the guard holds it'
    assert driver.limit_angle_rad > GUARD_HOLD_RAD + 7.0
    assert all(math.isfinite(p.out.voltage_V) and abs(p.out.voltage_V) <= U_MAX for p in run)


# -- no command outlives the timeout; recovery and latch as specified ---------------------------
def check_supervision(driver: MotorDriver, run: list[Period], clears: set[int]) -> None:
    """The driver's modes and voltages against the supervision's specification, in whole
    periods. Where the specification's boundary falls exactly on a period (an age of exactly the
    timeout) the float times may decide either way; the checks allow both there."""
    cfg = driver.config
    timeout = round(cfg.command_timeout_s / DT_S)
    recovery = round(cfg.command_recovery_s / DT_S)
    last = entry = None
    chain = strict_chain = None     # first command of the unbroken flow since the entry
    release_from = t_entry = 0.0
    cleared = False                 # clear_latch() since the last entry
    mode = WAITING
    for p in run:
        k, out = p.k, p.out
        if k in clears:
            cleared = True
        if p.accepted:
            flowing = last is not None and entry is not None and last > entry
            if not flowing or k - last > timeout:
                chain = k
            if not flowing or k - last >= timeout:
                strict_chain = k
            last = k
        age = None if last is None else k - last
        assert math.isfinite(out.voltage_V) and abs(out.voltage_V) <= U_MAX
        if last is None:
            assert (out.mode, out.voltage_V) == (WAITING, 0.0), f'period {k}: nothing sent yet'
            continue
        assert out.mode is not WAITING, f'period {k}: a command arrived at {last}'
        if out.entered_failsafe:
            assert mode is NORMAL and age >= timeout, f'period {k}: fault at age {age}'
            entry, t_entry = k, p.t_s
            # The ramp starts at the target that holds the fault angle against the worst pull.
            release_from = max(p.theta_rad, 0.0) * (1.0 + min(WORST.q, 0.0) / (WORST.r * KP))
            chain = strict_chain = None
            cleared = False
        if out.left_failsafe:
            assert mode is FAILSAFE and age <= timeout, f'period {k}'
            assert cleared or not cfg.failsafe_latch, f'period {k}: left a latched fail-safe'
            assert chain is not None and k - chain >= recovery, \
                f'period {k}: left after commands flowed from {chain}'
        assert out.mode is mode or out.entered_failsafe or out.left_failsafe or \
            mode is WAITING, f'period {k}: {mode} -> {out.mode} without an event'
        mode = out.mode
        if age > timeout:
            assert mode is FAILSAFE, f'period {k}: the command of period {last} still in force'
        if mode is NORMAL:
            in_force = run[last].sent_V
            assert in_force is not None
            clipped = min(max(in_force, -U_MAX), U_MAX)
            limit = driver.angle_loop(driver.guard_angle_rad, p.theta_rad, p.omega_rad_s)
            assert out.voltage_V == min(clipped, limit), f'period {k}'
        else:
            ramp = min(1.0, (p.t_s - t_entry) / cfg.failsafe_release_s)
            release = driver.angle_loop(release_from * (1.0 - ramp), p.theta_rad, p.omega_rad_s)
            assert out.voltage_V == pytest.approx(release, rel=1e-12, abs=1e-12), f'period {k}'
            may_leave = cleared or not cfg.failsafe_latch
            assert not (may_leave and strict_chain is not None and age < timeout
                        and k - strict_chain > recovery), \
                f'period {k}: still releasing though commands flowed from {strict_chain}'


@PROPERTY
@given(blocks=blocks_with_clears, pad_mu=pad_mus, screw_efficiency=screw_efficiencies,
       latch=st.booleans())
def test_no_command_is_applied_past_the_timeout(blocks, pad_mu, screw_efficiency, latch):
    """After command_timeout_s without a valid command the voltage is the release loop's, never
    the stale command; and the rest of the supervision's specification (check_supervision)."""
    sent, clears = unroll(blocks, RUN_PERIODS)
    note(f'arrived: {timeline(sent)}; clear_latch() at {sorted(clears)}')
    actions = {k: MotorDriver.clear_latch for k in clears}
    driver, run = run_corner(PARAMS, sent, pad_mu, screw_efficiency,
                             DriverConfig(failsafe_latch=latch), actions)
    check_supervision(driver, run, clears)
    target(sum(p.out.entered_failsafe or p.out.left_failsafe for p in run),
           label='fail-safe entries and exits')
    event('regime', describe(run))
    event('latch', 'latched, cleared' if latch and clears else 'latched' if latch else 'no latch')


# -- the release always ends --------------------------------------------------------------------
RELEASED_N = 100.0


@PROPERTY
@given(blocks=command_blocks, pad_mu=st.one_of(st.just(TAN_ALPHA), pad_mus),
       screw_efficiency=screw_efficiencies)
def test_after_the_last_command_the_brake_releases(blocks, pad_mu, screw_efficiency):
    """Whatever came before, 0.3 s of it, the brake is released once the controller is gone.

    Below tan(alpha) the wedge does not self-lock: the ramp's 0.3 s and the loop's settling
    bring the force within 100 N of zero, from either side, by 0.35 s after the fault. Above
    it the pull of the self-locking wedge (up to 10.8 V at the guard angle) leaves the loop
    little voltage to follow the ramp with; the release still ends, below 100 N by 0.55 s
    after the fault (0.48 s from the guard's hold at mu 0.6, eta 0.585). There a
    lying -12 V may have pulled the wedge past the point of no return on the release side,
    where this linear plant keeps retracting (a real wedge stops at its end stop, the pads
    lifted): released, so only the force's upper bound is claimed.
    """
    prefix, _ = unroll(blocks, 300)
    sent = prefix + [None] * 620
    note(f'arrived: {timeline(sent)}')
    driver, run = run_corner(PARAMS, sent, pad_mu, screw_efficiency)
    last = max((p.k for p in run if p.accepted), default=None)
    if last is None:
        assert max(abs(p.clamp_force_N) for p in run) == 0.0     # never commanded, never moved
        return
    # The fault: the last entry, 10 or 11 periods after the last command (age 10 is the float
    # tie), or earlier if the commands that came in the fail-safe never brought it back.
    entry = max(p.k for p in run if p.out.entered_failsafe)
    assert entry <= last + 11
    assert all(p.out.mode is FAILSAFE for p in run[entry:])
    late = max(run[entry + 550:], key=lambda p: p.clamp_force_N)
    target(late.clamp_force_N, label='force 0.55 s after the fault, N')
    assert late.clamp_force_N <= RELEASED_N, \
        f'{late.clamp_force_N:.0f} N {late.t_s - run[entry].t_s:.3f} s after the fault'
    if pad_mu <= TAN_ALPHA:
        worst = max(run[entry + 350:], key=lambda p: abs(p.clamp_force_N))
        target(abs(worst.clamp_force_N), label='|force| 0.35 s after the fault, N')
        assert abs(worst.clamp_force_N) <= RELEASED_N, \
            f'{worst.clamp_force_N:.0f} N {worst.t_s - run[entry].t_s:.3f} s after the fault'


# -- the input gates ----------------------------------------------------------------------------
@PROPERTY
@given(order=st.lists(st.sampled_from('ABR'), max_size=40),
       first_a=st.integers(0, 50), first_b=st.integers(0, 50))
def test_one_writer_per_topic_whatever_the_interleaving(order, first_a, first_b):
    """Two processes named /ctl (A, B), each numbering its samples on from its own start, and a
    rogue (R), interleaved in any order: what the gate admits is one increasing sequence from
    /ctl, and once B speaks between two samples of A (or A between two of B) it is found."""
    gate = SourceGate('/ctl', 'motor_voltage')
    next_seq = {'A': first_a, 'B': first_b, 'R': 0}
    admitted = []
    for who in order:
        source = '/rogue' if who == 'R' else '/ctl'
        seq = next_seq[who]
        next_seq[who] += 1
        if gate.admit(source, seq) is None:
            assert source == '/ctl'
            admitted.append(seq)
    assert all(a < b for a, b in zip(admitted, admitted[1:]))
    assert gate.foreign['/rogue'] == order.count('R')
    named = [w for w in order if w != 'R']
    # Two changes of writer put one's sample between two consecutive ones of the other:
    # a_i < b_j < a_i + 1 has no integer solution, so one of them is refused.
    if sum(x != y for x, y in zip(named, named[1:])) >= 2:
        assert gate.duplicates >= 1


@PROPERTY
@given(samples=st.lists(st.tuples(st.integers(-5, 200), st.integers(0, 200)), max_size=40),
       strict=st.booleans())
def test_admitted_stamps_keep_every_rule(samples, strict):
    """Any stamps (ms) against any reader's clock (ms): the admitted ones are on the grid,
    within the window around the clock, never backwards, never a jump past the largest gap,
    and repeats only in a non-strict stream."""
    ms = 1_000_000
    gate = StampGate('encoder sample', 2 * ms, 20 * ms, on_grid=True, max_age_ns=30 * ms,
                     max_lead_ns=5 * ms, strictly_increasing=strict)
    admitted = []
    for stamp, now in samples:
        if gate.check(stamp * ms, now * ms) is None:
            assert stamp % 2 == 0 and now - 30 <= stamp <= now + 5
            if admitted:
                step = stamp - admitted[-1]
                assert (0 < step if strict else 0 <= step) and step <= 20
            admitted.append(stamp)
    assert gate.last_ns == (admitted[-1] * ms if admitted else None)
