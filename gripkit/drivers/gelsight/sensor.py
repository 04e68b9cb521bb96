"""The GelSight Mini reader: a latest-frame `TactileSensor` on a camera's raw frames.

The reader opens the stream node by its stable /dev/v4l/by-id path (`discovery`), keeps only the newest
frame in a background thread (no backlog, so no lag), decodes it the SDK's way (`decode`) and stamps it
with an injected clock. A sensor that stops delivering or is unplugged raises `SensorError` naming its serial
instead of hanging or returning None.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.clock import Clock, RealClock
from gripkit.drivers.base import TactileFrame, TactileSensor
from gripkit.drivers.gelsight.camera import CAPTURE_FPS, FrameSource, OpenCVSource
from gripkit.drivers.gelsight.decode import CROP_FRACTION, FRAME_SIZE, FrameDecoder
from gripkit.drivers.gelsight.discovery import (
    BY_ID_DIR,
    SensorInfo,
    check_serial,
    find_sensor,
    find_sensors,
    list_sensors,
    serial_from_path,
)
from gripkit.drivers.sensor_bookkeeping import ReadStats, SensorBookkeeping
from gripkit.errors import SensorError, UsageError

__all__ = [
    "FrameSource",
    "GelSightMini",
    "SensorInfo",
    "check_serial",
    "find_sensor",
    "find_sensors",
    "list_sensors",
]

log = logging.getLogger(__name__)


class GelSightMini(SensorBookkeeping, TactileSensor):
    """One GelSight Mini, opened by path, by serial (found under /dev/v4l/by-id) or on a given `FrameSource`.

    Timestamps and frame ages come from `clock`; waiting for frames is real time, since the camera is."""

    def __init__(
        self,
        path: Path | str | None = None,
        *,
        serial: str | None = None,
        source: FrameSource | None = None,
        clock: Clock | None = None,
        frame_size: tuple[int, int] = FRAME_SIZE,
        crop_fraction: float = CROP_FRACTION,
        fps: float = CAPTURE_FPS,
        warmup_frames: int = 15,
        max_failed_reads: int = 25,
        start_timeout_s: float = 5.0,
        by_id_dir: Path = BY_ID_DIR,
    ) -> None:
        if path is None and source is None:
            if serial is None:
                raise UsageError("open a GelSight Mini by path or by serial")
            info = find_sensor(serial, by_id_dir)
            path, serial = info.path, info.serial
        if serial is not None:
            check_serial(serial)
        self.path = Path(path) if path is not None else None
        if source is None:
            assert self.path is not None  # the only way to get here without a source is with a path
            source = OpenCVSource(self.path)
        self.source = source
        self.serial = serial or serial_from_path(self.path) or str(self.path or source.description)
        self.frame_size = (int(frame_size[0]), int(frame_size[1]))
        self.fps = float(fps)
        self._decoder = FrameDecoder(self.frame_size, crop_fraction)
        self._clock = clock or RealClock()
        self._period_s = 1.0 / self.fps
        self._warmup = int(warmup_frames)
        self._max_failed = int(max_failed_reads)
        self._start_timeout_s = float(start_timeout_s)
        self._new_frame = threading.Condition()
        self._latest: TactileFrame | None = None
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stats = ReadStats()
        self._reference: np.ndarray | None = None
        self.failed_reads = 0
        self.frames_received = 0

    @property
    def _where(self) -> str:
        return f"GelSight Mini {self.serial} ({self.path or self.source.description})"

    def start(self) -> None:
        """Open the source, discard the warm-up frames and wait for the first kept one."""
        if self._thread is not None:
            return
        try:
            self.source.open()
        except SensorError as exc:
            raise SensorError(f"{self._where}: {exc}") from None
        self._stop.clear()
        self._error, self._latest = None, None
        self._stats.restart()
        self._thread = threading.Thread(target=self._run, name=f"gelsight-{self.serial}", daemon=True)
        self._thread.start()
        with self._new_frame:
            ready = self._new_frame.wait_for(lambda: self._latest is not None or self._error, self._start_timeout_s)
            error = self._error
        if error or not ready:
            self.close()
            raise SensorError(error or f"{self._where}: no frame within {self._start_timeout_s:g} s of starting")

    def _run(self) -> None:
        """The reader thread: read, decode, keep only the newest frame."""
        seen = counter = failures = 0
        while not self._stop.is_set():
            try:
                raw = self.source.read()
            except Exception as exc:  # noqa: BLE001 - a driver error is a failed read, counted below
                log.debug("%s: read raised %s", self._where, exc)
                raw = None
            if self._stop.is_set():
                break
            timestamp = self._clock.now()
            image = self._decoder.decode(raw) if raw is not None else None
            if image is None:
                failures += 1
                self.failed_reads += 1
                if seen >= self._warmup:
                    self._stats.lost += 1  # a frame the camera was due to deliver that nobody can read
                if failures >= self._max_failed:
                    with self._new_frame:
                        self._error = (f"{self._where}: {failures} reads failed in a row "
                                       "(camera unplugged or stopped streaming)")
                        self._new_frame.notify_all()
                    return
                continue
            failures = 0
            seen += 1
            self.frames_received += 1
            if seen <= self._warmup:
                continue
            counter += 1
            with self._new_frame:
                self._latest = TactileFrame(image=image, timestamp_s=timestamp, counter=counter, serial=self.serial)
                self._new_frame.notify_all()

    def read_latest(self, timeout_s: float = 1.0) -> TactileFrame:
        """The newest frame, never one older than a frame period (waits for a fresh one if need be)."""
        return self._wait(lambda f: self._clock.now() - f.timestamp_s <= self._period_s, timeout_s)

    def read_next(self, after_counter: int, timeout_s: float = 1.0) -> TactileFrame:
        """The newest frame if it is newer than `after_counter`, else the next one to arrive."""
        return self._wait(lambda f: f.counter > after_counter, timeout_s)

    def _wait(self, acceptable: Callable[[TactileFrame], bool], timeout_s: float) -> TactileFrame:
        deadline = time.monotonic() + timeout_s
        with self._new_frame:
            while True:
                if self._thread is None:
                    raise SensorError(f"{self._where} is not started (call start() first)")
                if self._error:
                    raise SensorError(self._error)
                frame = self._latest
                if frame is not None and acceptable(frame):
                    self._stats.returned(frame.counter)
                    return frame
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise SensorError(f"{self._where}: no frame within {timeout_s:g} s (sensor stalled?)")
                self._new_frame.wait(remaining)

    def close(self) -> None:
        """Stop the reader thread and release the device (a blocked read is woken by closing the source)."""
        thread, self._thread = self._thread, None
        self._stop.set()
        self.source.close()
        if thread is not None:
            thread.join(timeout=2.0)
            if thread.is_alive():
                log.warning("%s: reader thread did not stop within 2 s", self._where)
        with self._new_frame:
            self._new_frame.notify_all()

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "path": str(self.path) if self.path else None,
            "source": self.source.description,
            "crop_fraction": self._decoder.crop_fraction,
            "fps": self.fps,
        }
