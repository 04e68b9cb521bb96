"""Per sub-trial what a lab checks first: labels, opening ranges, slip frames, frame timing and dropped frames
(counter gaps: frames the sensor delivered that nobody recorded)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gripkit.dataset import FrameRecord, SubTrial, Trial
from gripkit.replay.frames import finite, json_number


@dataclass(frozen=True)
class SubTrialSummary:
    """One sub-trial at a glance; tuples hold one value per agent (agent 1, agent 2)."""

    index: int
    folder: str
    active_agent: int | None
    status: str
    pairs: int
    label_mm: tuple[float, ...] | None
    """The sub-trial's label by the rule: S for every agent; None where there is none (interrupted, empty)."""
    opening_range_mm: tuple[tuple[float, float] | None, ...] | None
    """(min, max) measured opening of each gripper over the sub-trial's frames that have one (None: none has)."""
    slip_frames: tuple[int, ...]
    frame_spacing_median_s: float | None
    frame_spacing_max_s: float | None
    """Spacing of consecutive sensor timestamps, all sensors pooled (None where none were recorded)."""
    dropped_frames: tuple[int | None, ...]
    """Counter gaps per sensor (None where the counters were not recorded)."""

    def to_json(self) -> dict[str, Any]:
        ranges = self.opening_range_mm
        return {
            "index": self.index,
            "folder": self.folder,
            "active_agent": self.active_agent,
            "status": self.status,
            "pairs": self.pairs,
            "label_mm": [json_number(v) for v in self.label_mm] if self.label_mm else None,
            "opening_range_mm": [list(r) if r else None for r in ranges] if ranges else None,
            "slip_frames": list(self.slip_frames),
            "frame_spacing_median_s": self.frame_spacing_median_s,
            "frame_spacing_max_s": self.frame_spacing_max_s,
            "dropped_frames": list(self.dropped_frames),
        }


def replay_summary(trial: Trial) -> list[SubTrialSummary]:
    """Every sub-trial of `trial` (complete, interrupted, in flight), by index."""
    return [_summarise(sub) for sub in trial.sub_trials()]


def _summarise(sub: SubTrial) -> SubTrialSummary:
    frames = sub.frames
    agents = range(sub.agents)
    openings = np.array([f.measured_opening_mm for f in frames], dtype=float).reshape(-1, sub.agents)
    spacing = np.concatenate([finite(np.diff([f.sensor_timestamps_s[i] for f in frames])) for i in agents])
    return SubTrialSummary(
        index=sub.index,
        folder=sub.folder,
        active_agent=sub.active_agent,
        status=sub.status,
        pairs=len(frames),
        label_mm=sub.labels_mm,
        opening_range_mm=_ranges(openings) if frames else None,
        slip_frames=tuple(sum(f.slip[i] for f in frames) for i in agents),
        frame_spacing_median_s=float(np.median(spacing)) if spacing.size else None,
        frame_spacing_max_s=float(spacing.max()) if spacing.size else None,
        dropped_frames=tuple(_counter_gaps(frames, i) for i in agents),
    )


def _ranges(openings: np.ndarray) -> tuple[tuple[float, float] | None, ...]:
    """(min, max) per gripper over the finite openings (a frame without a measured opening is skipped)."""
    ranges = []
    for column in openings.T:
        values = finite(column)
        ranges.append((float(values.min()), float(values.max())) if values.size else None)
    return tuple(ranges)


def _counter_gaps(frames: list[FrameRecord], sensor: int) -> int | None:
    counters = [f.sensor_counters[sensor] for f in frames]
    if any(c is None for c in counters):
        return None  # not recorded (an imported dataset): unknown, not zero
    return int(sum(max(0, b - a - 1) for a, b in zip(counters, counters[1:], strict=False)))  # type: ignore[operator]
