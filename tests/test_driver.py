"""The motor driver's supervision, in-process and table-driven (no node, no clock).

Command watchdog, fail-safe release, recovery and latch, the over-force guard, clipping and the
refusal of implausible commands, each stepped by the test in simulated time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ewb_plant.driver import DriverConfig, DriverMode, MotorDriver
from ewb_plant.model import clamp_force_for_motor_angle, k_drive, reduced_coefficients

from supervision_support import run_corner

NORMAL, FAILSAFE, WAITING = DriverMode.NORMAL, DriverMode.FAILSAFE, DriverMode.WAITING
INF, NAN = math.inf, math.nan


def up(x: float) -> float:
    """The next float above ``x``: one ulp more."""
    return math.nextafter(x, INF)


def down(x: float) -> float:
    return math.nextafter(x, -INF)


@pytest.fixture
def driver(params):
    return MotorDriver(params)


# -- the watchdog's boundary --------------------------------------------------------------------
# A command whose age equals command_timeout_s is still in force; one nanosecond older (the
# stamps' resolution) it is stale. Times resolve to the nanosecond, so an age one ulp past the
# timeout is *at* it: the boundary is the driver's comparison, not the rounding of a float.
STALE_CASES = {
    'age equals the timeout: in force': (0.0, 0.01, 0.01, False),
    'one ulp short of the timeout: in force': (0.0, 0.01, down(0.01), False),
    'one ulp past the timeout (below a nanosecond): in force': (0.0, 0.01, up(0.01), False),
    'one nanosecond past the timeout: stale': (0.0, 0.01, 0.01 + 1e-9, True),
    'on the period grid, 0.399 - 0.299: in force': (0.299, 0.1, 0.399, False),
    'dyadic times, age equals the timeout: in force': (0.5, 2.0 ** -7, 0.5 + 2.0 ** -7, False),
    'dyadic times, one nanosecond past: stale': (0.5, 2.0 ** -7, 0.5 + 2.0 ** -7 + 1e-9, True),
    'long after: stale': (0.25, 0.01, 0.5, True),
}


@pytest.mark.parametrize('t_command, timeout, t_step, stale', STALE_CASES.values(),
                         ids=STALE_CASES.keys())
def test_stale_exactly_past_the_timeout(params, t_command, timeout, t_step, stale):
    d = MotorDriver(params, DriverConfig(command_timeout_s=timeout))
    d.command(2.5, t_command)
    assert d.step(t_command, 0.0, 0.0).mode is NORMAL
    out = d.step(t_step, 0.0, 0.0)
    assert out.command_age_s == t_step - t_command
    if stale:
        assert (out.mode, out.entered_failsafe, d.failsafe_entries) == (FAILSAFE, True, 1)
        assert out.voltage_V == 0.0       # released position, at rest: the loop asks nothing
    else:
        assert (out.mode, out.entered_failsafe, out.voltage_V) == (NORMAL, False, 2.5)


def test_the_timeout_boundary_on_the_lockstep_grid_is_the_same_at_every_period(params):
    """The lockstep plant's times are k * 1e6 * 1e-9: a command exactly ten periods old is in
    force and eleven periods old is stale at every k (on floats the tie fell either way, for
    about half of all k), and a gap of exactly the timeout never restarts the recovery."""
    d = MotorDriver(params, DriverConfig(command_timeout_s=0.01, command_recovery_s=0.05))
    t = [k * 1_000_000 * 1e-9 for k in range(100_012)]
    wrong = []
    for k in range(0, 100_000, 7):
        d.reset()
        d.command(2.5, t[k])
        d.step(t[k], 0.0, 0.0)
        at, past = d.step(t[k + 10], 0.0, 0.0).mode, d.step(t[k + 11], 0.0, 0.0).mode
        if (at, past) != (NORMAL, FAILSAFE):
            wrong.append((k, at, past))
    assert not wrong, wrong[:5]


def test_a_time_that_is_not_finite_never_keeps_a_command_in_force(params):
    d = MotorDriver(params)
    with pytest.raises(ValueError, match='now_s=nan'):
        d.command(2.5, NAN)
    d.command(2.5, 0.0)
    assert d.step(0.0, 0.0, 0.0).mode is NORMAL
    out = d.step(NAN, 0.0, 0.0)                   # a clock that cannot be read: fail safe
    assert (out.mode, out.entered_failsafe) == (FAILSAFE, True)


@pytest.mark.parametrize('theta, omega', [(NAN, 0.0), (1.0, NAN), (INF, 0.0)])
def test_an_encoder_that_cannot_be_read_switches_the_bridge_off(params, theta, omega):
    """No angle, no guard: 0 V, in normal operation (here a lying +12 V) and in the fail-safe."""
    d = MotorDriver(params)
    d.command(12.0, 0.0)
    out = d.step(0.0, theta, omega)
    assert (out.mode, out.voltage_V, out.guarded) == (NORMAL, 0.0, True)
    out = d.step(1.0, theta, omega)
    assert (out.mode, out.voltage_V) == (FAILSAFE, 0.0)


# -- before the first command -------------------------------------------------------------------
def test_waiting_before_the_first_command_is_no_fault(driver):
    steps = [driver.step(k * 1e-3, 0.0, 0.0) for k in range(100)]
    assert {s.mode for s in steps} == {WAITING}
    assert {s.voltage_V for s in steps} == {0.0}
    assert {s.command_age_s for s in steps} == {INF}
    assert driver.failsafe_entries == 0 and not any(s.entered_failsafe for s in steps)


def test_the_first_command_applies_at_once_without_recovery(driver):
    driver.step(0.0, 0.0, 0.0)
    driver.command(-3.0, 0.05)
    out = driver.step(0.05, 0.0, 0.0)
    assert (out.mode, out.voltage_V, out.left_failsafe, out.command_age_s) == \
        (NORMAL, -3.0, False, 0.0)


def test_a_first_command_already_stale_leaves_the_driver_waiting(driver):
    driver.command(4.0, 0.0)
    out = driver.step(0.02, 0.0, 0.0)
    assert (out.mode, out.voltage_V, out.entered_failsafe) == (WAITING, 0.0, False)


# -- the release ramp ---------------------------------------------------------------------------
def worst_pull(params):
    """eq 40 at the friction and screw efficiency the driver is designed for (its defaults)."""
    cfg = DriverConfig()
    return reduced_coefficients(params, cfg.guard_pad_mu_max, cfg.guard_screw_efficiency_min)


def release_start(params, driver) -> float:
    """The first release target per rad of fault angle: the proportional loop holds theta where
    q theta = r kp (target - theta) (eq 39 at rest), so holding the fault angle against the
    worst pull takes a target 1 + q/(r kp) of it (0.974 with the defaults)."""
    c = worst_pull(params)
    return 1.0 + min(c.q, 0.0) / (c.r * driver.kp)


def faulted(driver, theta_rad: float) -> float:
    """Command, then silence until the driver releases at ``theta_rad``; the fault's time."""
    driver.command(6.0, 0.0)
    driver.step(0.0, theta_rad, 0.0)
    t_fault = 0.011
    out = driver.step(t_fault, theta_rad, 0.0)
    assert out.entered_failsafe
    c = worst_pull(driver.params)
    # At rest the first release voltage holds the wedge against the worst pull, q theta / r
    # (-0.24 V at 2 rad); below 0 rad the target is 0 rad.
    expected = c.q * theta_rad / c.r if theta_rad >= 0 else min(driver.kp * -theta_rad, 12.0)
    assert out.voltage_V == pytest.approx(expected, rel=1e-12)
    return t_fault


# Held at 2 rad (omega 0) the loop stays unsaturated (kp * 2 rad ~ 9.2 V < U_max), so the
# target can be read back from the voltage: target = theta + u / kp.
RAMP_FRACTIONS = (0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 10.0)


@pytest.mark.parametrize('fraction', RAMP_FRACTIONS)
def test_release_target_ramps_from_the_fault_angle_to_zero(params, driver, fraction):
    theta = 2.0
    t_fault = faulted(driver, theta)
    out = driver.step(t_fault + fraction * driver.config.failsafe_release_s, theta, 0.0)
    assert out.mode is FAILSAFE and not out.entered_failsafe
    expected_target = release_start(params, driver) * theta * (1.0 - min(fraction, 1.0))
    assert theta + out.voltage_V / driver.kp == pytest.approx(expected_target, abs=1e-12)


@pytest.mark.parametrize('theta, omega', [(2.0, 0.0), (2.0, 150.0), (1.0, -80.0),
                                          (0.0, 300.0), (91.6, 0.0), (-5.0, 0.0)])
def test_release_voltage_is_the_angle_loop_and_ignores_the_stale_command(params, driver, theta,
                                                                         omega):
    t_fault = faulted(driver, 2.0)
    t = t_fault + 0.4 * driver.config.failsafe_release_s
    target = release_start(params, driver) * 2.0 * 0.6
    expected = min(max(driver.kp * (target - theta) - driver.kd * omega, -12.0), 12.0)
    out = driver.step(t, theta, omega)
    assert out.voltage_V == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert out.voltage_V != 6.0


def test_release_from_a_negative_angle_targets_zero_not_below(driver):
    t_fault = faulted(driver, -3.0)
    out = driver.step(t_fault + 0.1, -3.0, 0.0)
    # Target 0 rad from the start: pulled back up to the released position, saturated.
    assert out.voltage_V == pytest.approx(min(driver.kp * 3.0, 12.0))


@pytest.mark.parametrize('after_s', (0.3, 0.31, 1.0, 100.0))
def test_after_the_ramp_the_target_stays_at_zero(driver, after_s):
    t_fault = faulted(driver, 2.0)
    for theta in (0.5, -0.5):
        out = driver.step(t_fault + after_s, theta, 0.0)
        assert out.voltage_V == pytest.approx(-driver.kp * theta, rel=1e-12)


# -- recovery and the latch ---------------------------------------------------------------------
# On the 1 kHz period grid, with the timeout and the recovery whole periods: the driver decides
# on the stamps' nanoseconds, so every age is exact and each boundary is the driver's rule.
DT = 1e-3
TIMEOUT_PERIODS, RECOVERY_PERIODS = 10, 20


def timeline(params, periods, commands, latch=False, clears=()):
    """Step the driver at rest over ``periods``; a 1 V command arrives in each period of the
    ranges ``commands``, ``clear_latch()`` is called at the start of each period in ``clears``.
    Returns (steps, the periods it entered the fail-safe, the periods it left it, the values
    clear_latch returned)."""
    cfg = DriverConfig(command_timeout_s=TIMEOUT_PERIODS * DT,
                       command_recovery_s=RECOVERY_PERIODS * DT, failsafe_latch=latch)
    d = MotorDriver(params, cfg)
    arriving = {k for r in commands for k in r}
    steps, cleared = [], []
    for k in range(periods):
        if k in clears:
            cleared.append(d.clear_latch())
        if k in arriving:
            d.command(1.0, k * DT)
        steps.append(d.step(k * DT, 0.0, 0.0))
    entered = [k for k, s in enumerate(steps) if s.entered_failsafe]
    left = [k for k, s in enumerate(steps) if s.left_failsafe]
    assert d.failsafe_entries == len(entered)
    return steps, entered, left, cleared


# name: (latch, command ranges, clear_latch periods, entered, left)
RECOVERY_CASES = {
    'commands never stop: never a fault': (False, [range(0, 200)], (), [], []),
    'silence after the last command: released 11 periods later': (
        False, [range(0, 30)], (), [40], []),
    'resumed commands: normal after exactly the recovery time': (
        False, [range(0, 30), range(50, 200)], (), [40], [70]),
    'a gap longer than the timeout restarts the recovery': (
        False, [range(0, 30), range(50, 56), range(67, 200)], (), [40], [87]),
    'a gap of one period past the timeout restarts it': (
        False, [range(0, 30), range(50, 56), range(66, 200)], (), [40], [86]),
    'a gap of exactly the timeout does not restart it': (
        False, [range(0, 30), range(50, 56), range(65, 200)], (), [40], [70]),
    # "Flowing" is the watchdog's word: the last command not yet stale. Commands 50-64 carry
    # the driver to period 70; it leaves, applies the 64th until it is stale, releases again.
    'flowing means not stale: commands that just stopped still count': (
        False, [range(0, 30), range(50, 65)], (), [40, 75], [70]),
    'a second fault after recovery': (
        False, [range(0, 30), range(50, 100), range(130, 200)], (), [40, 110], [70, 150]),
    'latch: fail-safe held while commands flow': (
        True, [range(0, 30), range(50, 200)], (), [40], []),
    'latch cleared while commands flow: normal at once': (
        True, [range(0, 30), range(50, 200)], (150,), [40], [150]),
    'latch cleared before commands resume: normal after the recovery time': (
        True, [range(0, 30), range(50, 200)], (45,), [40], [70]),
    'latch cleared, then a second fault latches again': (
        True, [range(0, 30), range(50, 100), range(130, 200)], (45,), [40, 110], [70]),
    'latch cleared while commands are stale: still waits for them': (
        True, [range(0, 30), range(120, 200)], (60,), [40], [140]),
}


@pytest.mark.parametrize('latch, commands, clears, entered, left', RECOVERY_CASES.values(),
                         ids=RECOVERY_CASES.keys())
def test_recovery_and_latch(params, latch, commands, clears, entered, left):
    steps, got_entered, got_left, _ = timeline(params, 200, commands, latch, clears)
    assert (got_entered, got_left) == (entered, left)
    # Between the events the mode is what they say, and a normal period applies the command.
    mode = NORMAL
    for k, s in enumerate(steps):
        mode = FAILSAFE if k in entered else NORMAL if k in left else mode
        assert s.mode is mode, f'period {k}'
        if mode is NORMAL:
            assert s.voltage_V == 1.0 and s.command_age_s <= TIMEOUT_PERIODS * DT


def test_clear_latch_says_whether_a_latch_was_cleared(params):
    *_, cleared = timeline(params, 120, [range(0, 30)], latch=True, clears=(10, 45, 50))
    assert cleared == [False, True, False]
    *_, cleared = timeline(params, 120, [range(0, 30)], latch=False, clears=(45,))
    assert cleared == [False]


def test_refused_commands_do_not_count_as_flowing(params):
    d = MotorDriver(params, DriverConfig(command_timeout_s=TIMEOUT_PERIODS * DT,
                                         command_recovery_s=RECOVERY_PERIODS * DT))
    d.command(1.0, 0.0)
    d.step(0.0, 0.0, 0.0)
    for k in range(1, 200):
        with pytest.raises(ValueError):
            d.command(NAN, k * DT)
        out = d.step(k * DT, 0.0, 0.0)
    assert out.mode is FAILSAFE and d.failsafe_entries == 1


# -- plausibility and clipping ------------------------------------------------------------------
U_MAX = 12.0
PLAUSIBLE = {
    'zero': (0.0, True), 'U_max': (U_MAX, True), '-U_max': (-U_MAX, True),
    'beyond U_max, within the factor (clipped)': (50.0, True),
    '10 x U_max exactly': (120.0, True), '-10 x U_max exactly': (-120.0, True),
    'one ulp beyond 10 x U_max': (up(120.0), False), '-(one ulp beyond)': (-up(120.0), False),
    '1e9': (1e9, False), '-1e9': (-1e9, False),
    'NaN': (NAN, False), '+inf': (INF, False), '-inf': (-INF, False),
}


@pytest.mark.parametrize('voltage, plausible', PLAUSIBLE.values(), ids=PLAUSIBLE.keys())
def test_implausible_commands_are_refused_by_plausible_and_command(driver, voltage, plausible):
    assert driver.plausible(voltage) is plausible
    driver.command(3.0, 0.0)
    driver.step(0.0, 0.0, 0.0)
    if plausible:
        driver.command(voltage, 0.005)
        expected, age = min(max(voltage, -U_MAX), U_MAX), 0.0
    else:
        with pytest.raises(ValueError, match=r'voltage=.*not a plausible command') as info:
            driver.command(voltage, 0.005)
        assert repr(voltage) in str(info.value)
        expected, age = 3.0, 0.005    # the refused one changed nothing
    out = driver.step(0.005, 0.0, 0.0)
    assert (out.mode, out.voltage_V, out.command_age_s) == (NORMAL, expected, age)


CLIP_CASES = {
    'within the supply': (7.5, 7.5, False),
    'exactly U_max': (U_MAX, U_MAX, False),
    'exactly -U_max': (-U_MAX, -U_MAX, False),
    'one ulp above U_max': (up(U_MAX), U_MAX, True),
    'twice U_max': (24.0, U_MAX, True),
    'far below -U_max': (-119.0, -U_MAX, True),
}


@pytest.mark.parametrize('command, applied, clipped', CLIP_CASES.values(), ids=CLIP_CASES.keys())
def test_clipping_at_u_max(driver, command, applied, clipped):
    driver.command(command, 0.0)
    out = driver.step(0.0, 0.0, 0.0)
    assert (out.voltage_V, out.clipped, out.guarded) == (applied, clipped, False)


# -- the over-force guard, one step -------------------------------------------------------------
def test_guard_angle_is_the_no_return_angle_at_the_worst_friction(driver, params):
    worst = reduced_coefficients(params, 0.6, 0.585)
    # u = q theta / r holds the self-locking wedge (eq 39 at rest); beyond U_max r / -q no
    # voltage can: 99.08 rad, ~46.7 kN at mu 0.6 - tighter than the 60 kN angle (127 rad).
    assert driver.limit_angle_rad == pytest.approx(U_MAX * worst.r / -worst.q)
    assert driver.limit_angle_rad == pytest.approx(99.08, abs=0.01)
    assert driver.guard_angle_rad == pytest.approx(0.9 * driver.limit_angle_rad)


@pytest.mark.parametrize('command', (-12.0, -3.0, 0.0, 4.0, 12.0, 30.0))
@pytest.mark.parametrize('theta_frac', (0.0, 0.5, 1.0))
def test_guard_transparent_below_the_guard_angle(driver, command, theta_frac):
    # Up to the angle where the guard's own loop asks U_max, at rest, no command is lowered.
    theta = theta_frac * (driver.guard_angle_rad - U_MAX / driver.kp)
    driver.command(command, 0.0)
    out = driver.step(0.0, theta, 0.0)
    assert out.voltage_V == min(max(command, -U_MAX), U_MAX) and not out.guarded


@pytest.mark.parametrize('excess_rad, omega, command', [
    (0.0, 0.0, 3.0), (1.0, 0.0, 12.0), (1.0, 0.0, 60.0), (0.5, 100.0, 12.0),
    (5.0, 0.0, 12.0), (-1.0, 400.0, 12.0)])
def test_guard_lowers_commands_to_its_angle_loop(driver, excess_rad, omega, command):
    theta = driver.guard_angle_rad + excess_rad
    limit = min(max(driver.kp * -excess_rad - driver.kd * omega, -U_MAX), U_MAX)
    driver.command(command, 0.0)
    out = driver.step(0.0, theta, omega)
    assert out.guarded and out.voltage_V == pytest.approx(limit, rel=1e-12, abs=1e-12)
    assert out.voltage_V <= 0.0 < command
    assert out.clipped is (command > U_MAX)


def test_guard_never_raises_a_command(driver):
    theta = driver.guard_angle_rad + 1.0            # the guard's limit is -kp rad
    driver.command(-11.0, 0.0)
    out = driver.step(0.0, theta, 0.0)
    assert (out.voltage_V, out.guarded) == (-11.0, False)


# -- the over-force guard, closed loop over the friction range ----------------------------------
MU_GRID = tuple(np.round(np.linspace(0.0, 0.6, 13), 3))
ETA_MIN = 0.585


@pytest.mark.parametrize('mu', MU_GRID)
def test_guard_limits_a_lying_full_voltage_at_every_friction(params, mu):
    """+12 V for 1.5 s: the motor angle settles where eq 39 at rest meets the command through
    the guard, never past the point of no return, and the force stays below its limit."""
    driver, run = run_corner(params, [12.0] * 1500, mu, ETA_MIN)
    c = reduced_coefficients(params, mu, ETA_MIN)
    g, kp = driver.guard_angle_rad, driver.kp
    # Equilibria (q theta = r u) under +12 V alone and under the guard's u = kp (g - theta).
    open_loop = U_MAX * c.r / c.q if c.q > 0 else INF
    guarded = c.r * kp * g / (c.r * kp + c.q)
    settled = min(open_loop, guarded)
    theta_end = run[-1].theta_rad
    assert theta_end == pytest.approx(settled, rel=1e-4)
    assert run[-1].out.guarded == (guarded < open_loop)
    peak_theta = max(p.theta_rad for p in run)
    peak_force = max(p.clamp_force_N for p in run)
    assert peak_theta < driver.limit_angle_rad
    assert peak_force < params.max_clamp_force_N
    assert peak_force == pytest.approx(
        clamp_force_for_motor_angle(params, k_drive(params, mu), peak_theta), rel=1e-3)


@pytest.mark.parametrize('mu', MU_GRID)
def test_guard_transparent_to_a_controller_below_the_guard_angle(params, mu):
    """A controller holding half the guard angle is applied unchanged in every period."""
    law = MotorDriver(params)            # its angle loop serves as the controller's law
    target = 0.5 * law.guard_angle_rad
    driver, run = run_corner(params, lambda theta, omega: law.angle_loop(target, theta, omega),
                             mu, ETA_MIN, periods=400)
    assert [p.out.voltage_V for p in run] == [p.sent_V for p in run]
    assert not any(p.out.guarded or p.out.clipped for p in run)
    c = reduced_coefficients(params, mu, ETA_MIN)
    # The P loop settles short of (or past, when self-locking) its target: eq 39 at rest.
    settled = c.r * law.kp * target / (c.r * law.kp + c.q)
    assert run[-1].theta_rad == pytest.approx(settled, rel=1e-4)


# -- DriverConfig validation --------------------------------------------------------------------
# Each field's declared range (the node's parameter range too) is the one rule.
BAD_CONFIGS = [
    ('command_timeout_s', 0.0, '[0.0001, 10]'), ('command_timeout_s', -0.01, '[0.0001, 10]'),
    ('command_timeout_s', NAN, '[0.0001, 10]'), ('command_timeout_s', INF, '[0.0001, 10]'),
    ('command_recovery_s', -1e-3, '[0, 10]'), ('command_recovery_s', NAN, '[0, 10]'),
    ('failsafe_release_s', 0.0, '[0.001, 10]'), ('failsafe_release_s', -INF, '[0.001, 10]'),
    ('loop_bandwidth_rad_s', -150.0, '[1, 500]'), ('loop_bandwidth_rad_s', NAN, '[1, 500]'),
    # From ~700 rad/s the loop chatters at 1 kHz and a release at mu 0.6 does not finish.
    ('loop_bandwidth_rad_s', 700.0, '[1, 500]'),
    ('implausible_voltage_factor', 0.5, '[1, 1e+06]'),   # would refuse commands within U_max
    ('implausible_voltage_factor', INF, '[1, 1e+06]'),
    ('guard_pad_mu_max', -0.1, '[0, 2]'), ('guard_pad_mu_max', NAN, '[0, 2]'),
    ('guard_pad_mu_max', 20.0, '[0, 2]'),
    ('guard_screw_efficiency_min', 0.0, '[0.01, 1]'),
    ('guard_screw_efficiency_min', 1.01, '[0.01, 1]'),
    ('guard_screw_efficiency_min', NAN, '[0.01, 1]'),
    ('guard_margin', 0.0, '[0.01, 1]'), ('guard_margin', 1.5, '[0.01, 1]'),
    ('guard_margin', NAN, '[0.01, 1]'),
]


def test_every_bound_of_a_declared_range_is_accepted(params):
    import dataclasses
    for field in dataclasses.fields(DriverConfig):
        for bound in field.metadata.get('range', ()):
            MotorDriver(params, DriverConfig(**{field.name: bound}))   # builds, no error


@pytest.mark.parametrize('field, value, reason', BAD_CONFIGS,
                         ids=[f'{f}={v!r}' for f, v, _ in BAD_CONFIGS])
def test_bad_driver_config_names_the_field_and_value(field, value, reason):
    with pytest.raises(ValueError) as info:
        DriverConfig(**{field: value})
    message = str(info.value)
    assert message.startswith(f'{field}={value!r}: ') and reason in message
    assert '\n' not in message


@pytest.mark.parametrize('field, value', [
    ('guard_screw_efficiency_min', 1.0), ('guard_margin', 1.0), ('guard_pad_mu_max', 0.0),
    ('command_timeout_s', 1e-4), ('failsafe_latch', True)])
def test_edge_of_each_range_is_accepted(params, field, value):
    cfg = DriverConfig(**{field: value})
    assert getattr(cfg, field) == value
    assert MotorDriver(params, cfg).guard_angle_rad > 0


# -- a fault never pulls the wedge in -----------------------------------------------------------
def guard_hold(params, driver, mu: float, eta: float) -> float:
    """Where the guard's loop holds the wedge under a command above it: q theta = r kp (g -
    theta) (eq 39 at rest), 91.57 rad (43.2 kN) at mu 0.6, eta 0.585."""
    c = reduced_coefficients(params, mu, eta)
    return c.r * driver.kp * driver.guard_angle_rad / (c.r * driver.kp + c.q)


@pytest.mark.parametrize('mu', [mu for mu in MU_GRID if mu >= 0.2])
def test_a_fault_holds_the_wedge_where_it_found_it(params, mu):
    """+12 V until the guard holds the wedge at rest, then silence: from the fault on, the motor
    angle never exceeds the angle at the fault. (With the release target starting at the fault
    angle, the self-locking wedge was pulled 0.83 rad in at mu 0.6: 91.57 -> 92.40 rad.)"""
    driver, run = run_corner(params, [12.0] * 400 + [None] * 400, mu, ETA_MIN)
    entry = next(p for p in run if p.out.entered_failsafe)
    assert entry.theta_rad == pytest.approx(guard_hold(params, driver, mu, ETA_MIN), rel=1e-5)
    # (the wedge still creeps at 2e-5 rad/s when the fault comes: 1e-6 rad allowed for it)
    assert max(p.theta_rad for p in run[entry.k:]) <= entry.theta_rad + 1e-6


def test_faults_with_recoveries_between_do_not_ratchet_the_wedge_in(params):
    """From the guard's hold at mu 0.6, eta 0.585, a controller fails ten times, each time
    silent 11 periods and then sending 14 (which recovers: the commands flow until the last is
    stale). Before the release held the fault angle, each fault pulled the wedge in, 0.7 to 1.5
    rad a time (entries at 91.5, 92.3, 93.0 ... 99.0, 100.3, 101.8 rad): past the point of no
    return (99.1 rad) it ran away, 64 kN at the end of the run. Now no entry is deeper than the
    first."""
    sent = [12.0] * 150 + ([None] * 11 + [12.0] * 14) * 10 + [None] * 400
    driver, run = run_corner(params, sent, MU_GRID[-1], ETA_MIN)
    entries = [p.theta_rad for p in run if p.out.entered_failsafe]
    assert len(entries) == 11
    assert max(entries) == entries[0]
    assert max(p.theta_rad for p in run) < guard_hold(params, driver, MU_GRID[-1], ETA_MIN)
    assert max(p.clamp_force_N for p in run) < 43.2e3
