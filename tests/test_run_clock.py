"""The input timeouts' clock (ewb_runtime.run_clock.RunClock), offline: waits reported as the
take loop reports them (asked, entered, woke)."""

from __future__ import annotations

import pytest

from ewb_runtime.run_clock import MIN_STALL_S, RunClock


class Driven:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _clock() -> tuple[RunClock, Driven]:
    wall = Driven()
    return RunClock(clock=wall), wall


def _wait(clock: RunClock, wall: Driven, asked: float, took: float) -> float:
    entered = wall.t
    wall.t += took
    return clock.waited(asked, entered, wall.t)


def test_waits_on_time_or_a_little_late_keep_wall_time():
    clock, wall = _clock()
    for _ in range(1000):
        _wait(clock, wall, 0.0007, 0.0010)   # 0.3 ms late every period: not a stall
        wall.t += 0.0003                     # the loop's work
    assert clock.stalls == 0
    assert clock.now() == wall.t


def test_a_late_wait_is_left_out_beyond_what_it_asked():
    clock, wall = _clock()
    before = clock.now()
    after = _wait(clock, wall, 0.001, 0.081)         # asked 1 ms, woke 81 ms later
    assert after - before == pytest.approx(0.001)
    assert clock.stalls == 1 and clock.longest_s == pytest.approx(0.080)
    wall.t += 0.010                                  # running again: the clock runs on
    assert clock.now() - after == pytest.approx(0.010)


def test_the_loops_own_work_is_never_left_out():
    # A publish the middleware holds back 2 s, between two waits on time: a peer can cause
    # that (a stopped reader), so it counts against the peer in full.
    clock, wall = _clock()
    _wait(clock, wall, 0.001, 0.001)
    stamped = clock.now()
    wall.t += 2.0
    _wait(clock, wall, 0.0, 0.0)                     # the late loop's spin_once(0.0)
    assert clock.stalls == 0
    assert clock.now() - stamped == pytest.approx(2.0)


def test_lateness_below_the_minimum_is_never_left_out():
    clock, wall = _clock()
    _wait(clock, wall, 0.001, 0.001 + 0.999 * MIN_STALL_S)
    assert clock.stalls == 0 and clock.stalled_s == 0.0
    _wait(clock, wall, 0.001, 0.001 + MIN_STALL_S)
    assert clock.stalls == 1 and clock.stalled_s == pytest.approx(MIN_STALL_S)


def test_the_clock_never_goes_back():
    clock, wall = _clock()
    readings = []
    for took in (0.001, 0.090, 0.0, 0.030, 0.001):
        readings.append(clock.now())
        _wait(clock, wall, 0.001, took)
        readings.append(clock.now())
        wall.t += 0.0004
    assert readings == sorted(readings)


def test_a_peer_is_judged_on_the_time_this_process_ran():
    # Last heard 1 ms before this process stalled 80 ms in its wait; 5 ms after it resumed
    # the peer has been silent 6 ms of this process' time, not 86.
    clock, wall = _clock()
    heard = _wait(clock, wall, 0.001, 0.001)
    _wait(clock, wall, 0.001, 0.081)
    wall.t += 0.005
    assert clock.now() - heard == pytest.approx(0.006)
    assert clock.at(wall.t) == clock.now()
