"""What every latest-frame tactile sensor keeps beside its frames, real or simulated: the read counters and
this run's no-contact reference."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gripkit.drivers.base import TactileSensor
from gripkit.errors import SensorError, UsageError


class ReadStats:
    """Counts what reads of a latest-frame sensor returned.

    A latest-frame reader returns the newest frame, so the frames that arrived between two reads were
    skipped on purpose (`skipped`: at 25 fps and one read per gripper step that is most of them, 1044 over
    five trials); they are not lost. `lost` counts only frames that really went missing: reads of the camera
    that failed or did not decode after the warm-up, and slots the device delivered nothing in (as told by
    `returned(…, lost_between=…)`). `duplicates` counts reads that returned a frame again."""

    def __init__(self) -> None:
        self.skipped = 0
        self.lost = 0
        self.duplicates = 0
        self._last: int | None = None

    def returned(self, counter: int, lost_between: Callable[[int, int], int] | None = None) -> None:
        if self._last is not None:
            if counter <= self._last:
                self.duplicates += 1
            else:
                missing = lost_between(self._last, counter) if lost_between is not None else 0
                self.lost += missing
                self.skipped += counter - self._last - 1 - missing
        self._last = counter if self._last is None else max(self._last, counter)

    def restart(self) -> None:
        """A new run: the next read starts the count afresh (frames before it are not counted)."""
        self._last = None


class SensorBookkeeping:
    """What every latest-frame `TactileSensor` here keeps beside its frames, real or simulated: this run's
    no-contact reference and the read counters. Mixed in before `TactileSensor`; the class names itself in
    `_where` and creates `_stats` and `_reference` (None) in its constructor."""

    _stats: ReadStats
    _reference: np.ndarray | None
    _where: str

    def capture_reference(self, frames: int = 10) -> np.ndarray:
        self._reference = average_frames(self, frames)  # type: ignore[arg-type]  # mixed into a TactileSensor
        return self._reference.copy()

    @property
    def reference(self) -> np.ndarray:
        reference = self._reference
        if reference is None:
            raise SensorError(f"{self._where}: no reference frame captured in this run")
        return reference.copy()

    @property
    def dropped_frames(self) -> int:
        return self._stats.lost

    @property
    def skipped_frames(self) -> int:
        """Frames overwritten unread between two reads: a latest-frame reader's design, not a loss."""
        return self._stats.skipped

    @property
    def duplicate_frames(self) -> int:
        return self._stats.duplicates


def average_frames(sensor: TactileSensor, frames: int, timeout_s: float = 1.0) -> np.ndarray:
    """The mean of `frames` successive frames (uint8, rounded): a no-contact reference."""
    if frames < 1:
        raise UsageError(f"a reference needs at least 1 frame, got {frames}")
    frame = sensor.read_latest(timeout_s)
    total = frame.image.astype(np.float64)
    for _ in range(frames - 1):
        frame = sensor.read_next(frame.counter, timeout_s)
        total += frame.image
    return np.rint(total / frames).astype(np.uint8)
