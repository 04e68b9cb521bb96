"""Hands frames to the viewer and to the recording on threads of their own, so that a slow viewer (encoding, a
network link) never holds up the control loop or the collection routine.

Two lanes, because they promise different things. The live lane shows the newest frame: when its viewer falls
behind, the oldest waiting frame is dropped and counted. The recording lane (`--save`, `--display-save`) keeps
every frame offered: when it falls behind, the producer waits for room if it may (`gripkit view`, whose only
work is the view, and a simulated rig, whose clock does not run on while it waits); a real rig's routine or
control loop never waits for a disk, and a frame it could not wait for is counted as missing from the file."""

from __future__ import annotations

import threading
import typing
from collections import deque
from dataclasses import dataclass, replace

from gripkit.errors import GripkitError
from gripkit.view.frame import FrameRate, ViewFrame

QUEUE_FRAMES = 4
"""The live lane: a few frames of slack (160 ms at 25 Hz) absorb a viewer's hiccup without showing stale frames."""
RECORD_BACKLOG_FRAMES = 250
"""The recording lane: 10 s at 25 Hz (about 115 MB of raw frames) before the producer must wait or a frame is
left out; a rig's frames are encoded far faster than they come, so only a stalled disk or an unpaced simulation
fills it."""


class FrameWriter(typing.Protocol):
    """Where frames go: the rerun stream (`rerun_log.RerunWriter`), or anything else that shows them."""

    def write(self, frame: ViewFrame) -> None: ...
    def close(self) -> None: ...


class ViewStreamError(GripkitError):
    """The viewer stream failed (a full disk under --save, a bad frame); the run it watched is unaffected."""

    exit_code = 5


@dataclass(frozen=True)
class LaneCounts:
    """One lane's tally at the end: frames it was offered, wrote, and left out."""

    offered: int
    written: int
    left_out: int


class _Lane:
    """A bounded queue in front of one `FrameWriter`, drained by one thread. Full: drop the oldest waiting frame
    (`waits` false) or make `put` wait for room (`waits` true)."""

    def __init__(self, name: str, writer: FrameWriter, capacity: int, *, waits: bool) -> None:
        self.name = name
        self._writer = writer
        self._capacity = capacity
        self._waits = waits
        self._queue: deque[ViewFrame] = deque()
        self._ready = threading.Condition()
        self._closing = False
        self.failure: BaseException | None = None
        self.offered = self.written = self.left_out = 0
        self._thread = threading.Thread(target=self._drain, name=f"gripkit-view-{name}", daemon=True)
        self._thread.start()

    def put(self, frame: ViewFrame) -> None:
        with self._ready:
            self.offered += 1
            while self._waits and len(self._queue) >= self._capacity and self.failure is None and not self._closing:
                self._ready.wait()
            if self.failure is not None or self._closing:
                self.left_out += 1
                return
            if len(self._queue) >= self._capacity:
                self._queue.popleft()
                self.left_out += 1
            self._queue.append(frame)
            self._ready.notify_all()

    def close(self) -> None:
        """Write what is still queued, stop the thread, close the writer (a failure is kept in `failure`)."""
        with self._ready:
            self._closing = True
            self._ready.notify_all()
        self._thread.join()
        try:
            self._writer.close()
        except Exception as exc:  # noqa: BLE001 - reported as the lane's failure
            self.failure = self.failure or exc

    def counts(self) -> LaneCounts:
        with self._ready:
            return LaneCounts(self.offered, self.written, self.left_out)

    def _drain(self) -> None:
        while True:
            with self._ready:
                while not self._queue and not self._closing:
                    self._ready.wait()
                if not self._queue:
                    return
                frame = self._queue.popleft()
                self._ready.notify_all()  # room for a producer waiting on a full recording lane
            try:
                self._writer.write(frame)
            except Exception as exc:  # noqa: BLE001 - kept for close(); the watched run goes on
                with self._ready:
                    self.failure = exc
                    self.left_out += 1 + len(self._queue)
                    self._queue.clear()
                    self._ready.notify_all()
                return
            with self._ready:
                self.written += 1


class ViewSink:
    """The view's two lanes: `live` (drop-oldest, for a viewer) and `record` (every frame, for an .rrd file);
    either may be None. Use as a context manager; `offer` never waits for a viewer."""

    def __init__(self, live: FrameWriter | None = None, record: FrameWriter | None = None, *,
                 record_may_wait: bool = False, capacity: int = QUEUE_FRAMES,
                 record_backlog: int = RECORD_BACKLOG_FRAMES) -> None:
        self._rate = FrameRate()
        self.offered = 0
        self.live = None if live is None else _Lane("live", live, capacity, waits=False)
        self.record = None if record is None else _Lane("record", record, record_backlog, waits=record_may_wait)

    def offer(self, frame: ViewFrame) -> None:
        """Queue `frame` for each lane. Never waits for the live viewer; waits for the recording only when the
        sink was made with `record_may_wait`."""
        frame = replace(frame, rate_hz=self._rate.add(frame.time_s))
        self.offered += 1
        for lane in self._lanes():
            lane.put(frame)

    def close(self) -> None:
        """Drain and close both lanes; raise `ViewStreamError` naming the first that failed."""
        for lane in self._lanes():
            lane.close()
        for lane in self._lanes():
            if lane.failure is not None:
                cause = " ".join(str(lane.failure).split()) or type(lane.failure).__name__
                what = "the recording" if lane is self.record else "the live view"
                raise ViewStreamError(f"{what} stopped after {lane.written} frame(s): {cause}")

    def summary(self, *, recorded_to: str = "the recording", shown_in: str = "the live view") -> str:
        """One line for the end of a run: what each lane wrote, and what it left out and why."""
        parts = []
        if self.record is not None:
            counts = self.record.counts()
            part = f"{counts.written} frame(s) recorded to {recorded_to}"
            if counts.left_out:
                part += (f", {counts.left_out} of {counts.offered} left out (writing fell behind the rig, which "
                         f"does not wait for a disk)")
            parts.append(part)
        if self.live is not None:
            counts = self.live.counts()
            part = f"{counts.written} frame(s) shown in {shown_in}"
            if counts.left_out:
                part += f", {counts.left_out} skipped (the viewer fell behind; a live view shows the newest)"
            parts.append(part)
        return "; ".join(parts)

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

    def _lanes(self) -> list[_Lane]:
        return [lane for lane in (self.record, self.live) if lane is not None]
