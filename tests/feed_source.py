"""Frames handed to the real GelSight reader as bytes, as its camera would deliver them."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable

import numpy as np

from gripkit.drivers.gelsight.camera import FrameSource
from gripkit.errors import SensorError


class FeedSource(FrameSource):
    """Frames handed in as JPEG/MJPEG bytes : the same decode path as a camera's buffer.

    `feed` queues a frame as a camera would deliver it; `read` blocks until one is queued. `unplug` makes every
    read fail from then on, as a camera pulled from its USB port does."""

    def __init__(self, frames: Iterable[bytes] = (), *, description: str = "fed frames") -> None:
        self.description = description
        self._queue: deque[np.ndarray] = deque(np.frombuffer(f, dtype=np.uint8) for f in frames)
        self._ready = threading.Condition()
        self._closed = False
        self._unplugged = False

    def feed(self, data: bytes | np.ndarray) -> None:
        buffer = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else np.asarray(data).reshape(-1)
        with self._ready:
            self._queue.append(buffer)
            self._ready.notify_all()

    def unplug(self) -> None:
        with self._ready:
            self._unplugged = True
            self._ready.notify_all()

    def pending(self) -> int:
        """Frames fed that no read has taken yet."""
        with self._ready:
            return len(self._queue)

    def open(self) -> None:
        with self._ready:
            if self._unplugged:
                raise SensorError(f"cannot open {self.description}: unplugged")
            self._closed = False

    def read(self) -> np.ndarray | None:
        with self._ready:
            self._ready.wait_for(lambda: self._queue or self._closed or self._unplugged)
            if self._closed or self._unplugged:
                return None
            return self._queue.popleft()

    def close(self) -> None:
        with self._ready:
            self._closed = True
            self._ready.notify_all()
