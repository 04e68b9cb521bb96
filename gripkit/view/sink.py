"""Hands frames to the viewer on its own thread, so that a slow viewer (encoding, a network link) never holds up
the control loop or the collection routine: `offer` never blocks, and when the viewer falls behind the oldest
waiting frame is dropped (a live view wants the newest) and counted."""

from __future__ import annotations

import threading
import typing
from collections import deque
from dataclasses import replace

from ..errors import GripkitError
from .frame import FrameRate, ViewFrame

QUEUE_FRAMES = 4
"""A few frames of slack (160 ms at 25 Hz) absorb a viewer's hiccup without showing stale frames."""


class FrameWriter(typing.Protocol):
    """Where frames go: the rerun stream (`rerun_log.RerunWriter`), or anything else that shows them."""

    def write(self, frame: ViewFrame) -> None: ...
    def close(self) -> None: ...


class ViewStreamError(GripkitError):
    """The viewer stream failed (a full disk under --save, a bad frame); the run it watched is unaffected."""

    exit_code = 5


class ViewSink:
    """A bounded drop-oldest queue in front of a `FrameWriter`, drained by one thread; use as a context manager."""

    def __init__(self, writer: FrameWriter, capacity: int = QUEUE_FRAMES) -> None:
        self._writer = writer
        self._queue: deque[ViewFrame] = deque()
        self._capacity = capacity
        self._ready = threading.Condition()
        self._closing = False
        self._failure: BaseException | None = None
        self._rate = FrameRate()
        self.offered = 0
        self.dropped = 0
        self.written = 0
        self._thread = threading.Thread(target=self._drain, name="gripkit-view", daemon=True)
        self._thread.start()

    def offer(self, frame: ViewFrame) -> None:
        """Queue `frame` for the viewer; drop the oldest waiting one if the queue is full. Never blocks on the
        viewer (the lock is held only to append)."""
        frame = replace(frame, rate_hz=self._rate.add(frame.time_s))
        with self._ready:
            self.offered += 1
            if self._failure is not None or self._closing:
                self.dropped += 1
                return
            if len(self._queue) >= self._capacity:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(frame)
            self._ready.notify()

    def close(self) -> None:
        """Write what is still queued, stop the thread, close the writer; raise `ViewStreamError` if writing failed."""
        with self._ready:
            self._closing = True
            self._ready.notify()
        self._thread.join()
        try:
            self._writer.close()
        except Exception as exc:  # noqa: BLE001 - reported as the stream's failure below
            self._failure = self._failure or exc
        if self._failure is not None:
            cause = " ".join(str(self._failure).split()) or type(self._failure).__name__
            raise ViewStreamError(f"the live view stopped after {self.written} frame(s): {cause}")

    def summary(self) -> str:
        """One line for the end of a run: frames shown and dropped."""
        behind = " (the viewer fell behind)" if self.dropped else ""
        return f"live view: {self.written} frame(s) shown, {self.dropped} dropped{behind}"

    def __enter__(self) -> ViewSink:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:  # noqa: ANN001
        if exc_type is None:
            self.close()
            return
        try:  # the run's own error is the one to report
            self.close()
        except ViewStreamError:
            pass

    def _drain(self) -> None:
        while True:
            with self._ready:
                while not self._queue and not self._closing:
                    self._ready.wait()
                if not self._queue:
                    return
                frame = self._queue.popleft()
            try:
                self._writer.write(frame)
                self.written += 1
            except Exception as exc:  # noqa: BLE001 - kept for close(); the watched run goes on
                with self._ready:
                    self._failure = exc
                    self.dropped += len(self._queue)
                    self._queue.clear()
                return
