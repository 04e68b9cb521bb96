"""The clocks: a paced simulated clock gives the free-running run, tick for tick, only paced to the wall."""

from __future__ import annotations

import pytest

from gripkit.clock import ClockKind, PacedClock, RealClock, SimClock


class FakeWall:
    """A wall clock a test moves by hand; `wait` records what the paced clock waited for."""

    def __init__(self) -> None:
        self.t = 100.0
        self.waits: list[float] = []

    def __call__(self) -> float:
        return self.t

    def wait(self, seconds: float) -> None:
        self.waits.append(seconds)
        self.t += seconds


def test_a_paced_clock_waits_for_the_wall_to_catch_up() -> None:
    wall = FakeWall()
    clock = PacedClock(wall=wall, wait=wall.wait)
    clock.sleep(0.04)
    assert clock.now() == pytest.approx(0.04) and wall.waits == [pytest.approx(0.04)]
    wall.t += 0.01  # a tick computes for 10 ms of wall time: the simulated time does not move
    assert clock.now() == pytest.approx(0.04)
    clock.sleep(0.03)  # ...and the next wait is shorter by what the computing took
    assert clock.now() == pytest.approx(0.07) and wall.waits[-1] == pytest.approx(0.02)
    assert clock.max_lag_s == 0.0


def test_a_paced_clock_falling_behind_keeps_its_time_and_says_by_how_much() -> None:
    wall = FakeWall()
    clock = PacedClock(wall=wall, wait=wall.wait)
    wall.t += 0.25  # a quarter second of computing
    clock.sleep(0.04)
    assert clock.now() == pytest.approx(0.04)  # the simulated run is unchanged
    assert wall.waits == [] and clock.max_lag_s == pytest.approx(0.21)


def test_clock_kinds() -> None:
    assert ClockKind.of(RealClock()) is ClockKind.WALL
    assert ClockKind.of(SimClock()) is ClockKind.SIMULATED
    assert ClockKind.of(PacedClock()) is ClockKind.PACED
