"""What the viewer is handed per frame, and the two things it derives from it: the difference image and the rate."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

DIFFERENCE_GAIN = 4.0
"""A light touch changes a GelSight frame by a few grey levels: amplified by a fixed gain (not per frame, which
would make a still gel flicker) so that contact is visible; what passes 255 is clipped."""


@dataclass(frozen=True)
class ViewFrame:
    """One moment of the rig as shown: per-agent tuples in agent order (index 0 is agent 1).

    `time_s` is the sensors' timestamp (agent 1's) or None where none was recorded; `note` is the status line
    (trial, sub-trial, phase, active agent)."""

    index: int
    time_s: float | None
    images: tuple[np.ndarray, ...]
    references: tuple[np.ndarray | None, ...]
    openings_mm: tuple[float, ...]
    note: str = ""
    rate_hz: float | None = None
    """The rig's frame rate, counted where the frames arrive (`ViewSink.offer`), not where they are shown (which
    would count the viewer's drops); None: the writer counts."""


def difference_image(image: np.ndarray, reference: np.ndarray | None) -> np.ndarray | None:
    """|image - reference| per channel, amplified by `DIFFERENCE_GAIN`, as uint8; None without a reference of the
    same shape (a sensor whose reference is not taken yet shows its frame alone)."""
    if reference is None or reference.shape != image.shape:
        return None
    diff = np.abs(image.astype(np.int16) - reference.astype(np.int16)).astype(np.float32) * DIFFERENCE_GAIN
    return np.clip(diff, 0, 255).astype(np.uint8)


class FrameRate:
    """Frames per second over the last `window` frames' timestamps (0 until two have come)."""

    def __init__(self, window: int = 25) -> None:
        self._times: deque[float] = deque(maxlen=window)

    def add(self, time_s: float | None) -> float:
        if time_s is not None and math.isfinite(time_s):
            if self._times and time_s <= self._times[-1]:
                self._times.clear()  # a new trial's clock, or a sensor restarted: start counting again
            self._times.append(time_s)
        if len(self._times) < 2:
            return 0.0
        return (len(self._times) - 1) / (self._times[-1] - self._times[0])
