"""The input timeouts' clock (ewb_runtime.run_clock.RunClock), offline on a driven clock."""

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


def test_a_loop_on_time_keeps_wall_time():
    clock, wall = _clock()
    for _ in range(1000):
        clock.tick(0.001)
        wall.t += 0.0013               # late by 0.3 ms every period: not a stall
    assert clock.stalls == 0
    assert clock.now() == wall.t


def test_a_stall_is_taken_out_beyond_the_wait_asked():
    clock, wall = _clock()
    clock.tick(0.001)
    before = clock.now()
    wall.t += 0.081                    # asked 1 ms, woke 81 ms later
    after = clock.tick(0.001)
    assert after - before == pytest.approx(0.001)
    assert clock.stalls == 1 and clock.longest_s == pytest.approx(0.080)
    wall.t += 0.010                    # running again: the clock runs with the wall
    assert clock.now() - after == pytest.approx(0.010)


def test_gaps_below_the_minimum_are_never_excused():
    clock, wall = _clock()
    clock.tick(0.001)
    wall.t += 0.001 + 0.999 * MIN_STALL_S
    clock.tick(0.001)
    assert clock.stalls == 0 and clock.stalled_s == 0.0
    wall.t += 0.001 + MIN_STALL_S
    clock.tick(0.001)
    assert clock.stalls == 1 and clock.stalled_s == pytest.approx(MIN_STALL_S)


def test_a_long_wait_asked_is_no_stall():
    clock, wall = _clock()
    clock.tick(0.1)
    wall.t += 0.1
    clock.tick(0.1)
    assert clock.stalls == 0


def test_a_peer_timed_out_on_it_is_judged_on_the_time_this_process_ran():
    # A peer last heard at t0; this process stalls 80 ms; resumed, 5 ms more pass: the peer
    # has been silent 6 ms of this process' time (1 ms before the stall), not 86.
    clock, wall = _clock()
    clock.tick(0.001)
    wall.t += 0.001
    heard = clock.tick(0.001)
    wall.t += 0.080 + 0.001
    clock.tick(0.001)
    wall.t += 0.005
    assert clock.now() - heard == pytest.approx(0.006)
    assert clock.at(wall.t) == clock.now()
