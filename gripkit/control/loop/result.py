"""A run's result (`LoopResult`) and the statistics of the controller's ticks it reports."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from gripkit.clock import ClockKind
from gripkit.control.loop.approach import ApproachReport
from gripkit.control.loop.phases import Outcome
from gripkit.control.loop.schedule import PARTS
from gripkit.control.loop.ticklog import TickRecord
from gripkit.control.loop.truth import GroundTruthReport


@dataclass(frozen=True)
class LatencyStats:
    """Median and 99th percentile of one part of the tick's wall latency, in ms."""

    median_ms: float
    p99_ms: float

    @classmethod
    def of(cls, samples_ms: Sequence[float]) -> LatencyStats:
        if not samples_ms:
            return cls(0.0, 0.0)
        ordered = sorted(samples_ms)
        p99 = ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)]
        return cls(statistics.median(ordered), p99)


@dataclass
class TickStats:
    """What the controller's ticks add up to: latencies, count, achieved rate and repeated frames."""

    latency_ms: dict[str, list[float]] = field(default_factory=lambda: {part: [] for part in PARTS})
    ticks: int = 0
    first_start_s: float | None = None
    last_start_s: float | None = None
    last_counters: list[int | None] = field(default_factory=lambda: [None, None])
    repeated_frames: list[int] = field(default_factory=lambda: [0, 0])

    def count(self, record: TickRecord) -> None:
        self.ticks += 1
        if self.first_start_s is None:
            self.first_start_s = record.start_s
        self.last_start_s = record.start_s
        for part, value in record.latency_ms.items():
            self.latency_ms[part].append(value)
        for i, frame in enumerate(record.frames):
            if frame["counter"] == self.last_counters[i]:
                self.repeated_frames[i] += 1
            self.last_counters[i] = frame["counter"]

    @property
    def achieved_rate_hz(self) -> float:
        span = (self.last_start_s or 0.0) - (self.first_start_s or 0.0)
        return (self.ticks - 1) / span if span > 0 else 0.0

    def latency(self) -> dict[str, LatencyStats]:
        return {part: LatencyStats.of(samples) for part, samples in self.latency_ms.items()}


@dataclass(frozen=True)
class LoopResult:
    """The outcome of a run: success as in the paper, time to stable grasp, openings and tick statistics."""

    controller: str
    rate_hz: float
    hold_requested_s: float
    start_width_mm: tuple[float, float]
    success: bool
    outcome: str
    """The outcome line: the loop's ending and, on a simulated rig, what the ground truth contradicts."""
    ending: Outcome
    """How the loop itself ended (`outcome` says it in words)."""
    stable_grasp: bool
    time_to_stable_grasp_s: float | None
    """From the controller's first tick, i.e. after the approach (whose duration is in `approach`)."""
    held_s: float
    final_openings_mm: tuple[float, float]
    opening_difference_mm: float | None
    """Mean |opening 1 − opening 2| over the hold (measured openings), None without a hold."""
    ticks: int
    """The controller's ticks (the approach's are counted in `approach`)."""
    missed_ticks: int
    """Ticks that ended after their period, plus slots skipped because the loop was a whole period behind."""
    achieved_rate_hz: float
    latency: dict[str, LatencyStats]
    repeated_frames: tuple[int, int]
    """Ticks that got the same frame as the tick before (the sensor had nothing newer)."""
    ground_truth: GroundTruthReport | None
    """None on hardware: slip and damage are not observable there."""
    approach: ApproachReport | None
    """None when the approach was off (approach speed 0)."""
    log_path: str | None = None
    clock: ClockKind = ClockKind.WALL
    """Whether `missed_ticks` and `achieved_rate_hz` measure anything: only on the wall clock (a tick takes no
    simulated time); the wall `latency` is this machine's in every mode."""
    wall_lag_max_s: float | None = None
    """Paced simulation only: how far this machine fell behind the wall at worst."""

    @property
    def timed_on_wall(self) -> bool:
        return self.clock is ClockKind.WALL

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["clock"] = self.clock.value
        if not self.timed_on_wall:
            data["missed_ticks"] = data["achieved_rate_hz"] = None
        lag = data.pop("wall_lag_max_s")
        if lag is not None:
            data["wall_lag_max_ms"] = lag * 1000.0
        data["latency_ms"] = {part: {"median": s.median_ms, "p99": s.p99_ms} for part, s in self.latency.items()}
        del data["latency"]
        data["slip_observable"] = self.ground_truth is not None
        if self.ground_truth is None:
            data["ground_truth"] = "not observable on hardware (slip, damage and drops need the simulated rig)"
        return data
