"""What a replay on the rig produced: each driven frame, its fresh images and how far they are from the recording."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.replay.frames import json_number


@dataclass(frozen=True)
class ReplayedFrame:
    """One recorded frame driven again on the rig; pairs are (agent 1, agent 2)."""

    sub_trial: int
    frame: int
    commanded_mm: tuple[float, float]
    """What was sent: the recorded command (or the recorded opening where none was), clamped to the limits."""
    clamped: tuple[bool, bool]
    recorded_opening_mm: tuple[float, float]
    opening_mm: tuple[float, float]
    pixel_difference: tuple[float, float]
    """Mean absolute difference of fresh and recorded image, per sensor (0..255 per channel)."""
    files: tuple[str, str, str]
    """Fresh sensor 1, fresh sensor 2, side-by-side comparison, relative to the output folder."""

    @property
    def opening_error_mm(self) -> tuple[float, float]:
        """Replayed minus recorded measured opening."""
        return (self.opening_mm[0] - self.recorded_opening_mm[0], self.opening_mm[1] - self.recorded_opening_mm[1])

    def to_json(self) -> dict[str, Any]:
        return {
            "sub_trial": self.sub_trial,
            "frame": self.frame,
            "commanded_mm": [json_number(v) for v in self.commanded_mm],
            "clamped": list(self.clamped),
            "recorded_opening_mm": [json_number(v) for v in self.recorded_opening_mm],
            "opening_mm": [json_number(v) for v in self.opening_mm],
            "opening_error_mm": [json_number(v) for v in self.opening_error_mm],
            "pixel_difference": [json_number(v) for v in self.pixel_difference],
            "files": list(self.files),
        }


@dataclass(frozen=True)
class RigReplayResult:
    """Every replayed frame and where its images went."""

    trial: str
    out_dir: Path
    simulated: bool
    frames: list[ReplayedFrame] = field(default_factory=list)
    notes: tuple[str, ...] = ()

    def stats(self) -> dict[str, Any]:
        """Max |opening error| and mean pixel difference per agent, and how many commands were clamped."""
        errors = np.abs(np.array([f.opening_error_mm for f in self.frames], dtype=float).reshape(-1, 2))
        pixels = np.array([f.pixel_difference for f in self.frames], dtype=float).reshape(-1, 2)
        empty = not self.frames
        return {
            "frames": len(self.frames),
            "max_abs_opening_error_mm": [None if empty else json_number(errors[:, i].max()) for i in (0, 1)],
            "mean_pixel_difference": [None if empty else json_number(pixels[:, i].mean()) for i in (0, 1)],
            "clamped_commands": sum(sum(f.clamped) for f in self.frames),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "out_dir": str(self.out_dir),
            "simulated": self.simulated,
            "notes": list(self.notes),
            **self.stats(),
            "per_frame": [f.to_json() for f in self.frames],
        }


ReplayProgress = Callable[[int, int, ReplayedFrame], None]
"""Called after each replayed frame with (frames done, frames in the trial, the frame)."""
