"""Injected time.

Everything that waits or timestamps (driver polling, the emulator, the world, sensors, runners) takes a
`Clock`, so the simulated rig can run faster than real time in tests and paced to real time when asked. Both
simulated clocks give the same simulated run: a tick's computation takes no simulated time on either, so what
the simulated world sees never depends on how busy this machine is.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from enum import Enum
from typing import Protocol


class Clock(Protocol):
    """Monotonic seconds and a way to wait for them to pass."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class RealClock:
    """Wall time: `time.monotonic` and `time.sleep`. The clock for real hardware."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Free-running simulated time: `sleep` advances time at once instead of waiting.

    Threads may read `now()` concurrently (the emulated grippers answer from a server thread); time only
    moves when the caller that owns the simulation sleeps or calls `advance`.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._now = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.advance(seconds)

    def advance(self, seconds: float) -> None:
        with self._lock:
            self._now += seconds


class PacedClock(SimClock):
    """Simulated time paced to the wall: `sleep` advances simulated time at once, as `SimClock` does, then waits
    until the wall has caught up with it.

    The simulated run is the free-running one, tick for tick; only the pace differs (a person can watch it, a
    viewer can keep up). A machine too slow to keep the pace falls behind the wall instead of changing the
    run: `max_lag_s` says by how much at worst.
    """

    def __init__(
        self,
        start_s: float = 0.0,
        *,
        wall: Callable[[], float] = time.monotonic,
        wait: Callable[[float], None] = time.sleep,
    ) -> None:
        super().__init__(start_s)
        self._wall = wall
        self._wait = wait
        self._wall_origin_s = wall() - start_s
        self.max_lag_s = 0.0

    def sleep(self, seconds: float) -> None:
        super().sleep(seconds)
        ahead_s = self.now() - (self._wall() - self._wall_origin_s)
        if ahead_s > 0:
            self._wait(ahead_s)
        else:
            self.max_lag_s = max(self.max_lag_s, -ahead_s)


class ClockKind(Enum):
    """What a run's timing figures mean: on the wall clock a tick's own duration passes, so rates and missed
    ticks measure this machine; on a simulated clock ticks take no time and those figures say nothing."""

    WALL = "wall"
    SIMULATED = "simulated"
    PACED = "simulated, paced to the wall"

    @classmethod
    def of(cls, clock: Clock) -> ClockKind:
        if isinstance(clock, PacedClock):
            return cls.PACED
        return cls.SIMULATED if isinstance(clock, SimClock) else cls.WALL
