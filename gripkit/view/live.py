"""The live sources of the view: a rig watched on its own (`gripkit view`), and the frames collection and the
closed loop already read (`--display`), handed over on the working thread and shown on the sink's.

None of these moves a gripper: the view only reads sensors and gripper status.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gripkit.drivers.base import Rig, TactileFrame
from gripkit.errors import SensorError
from gripkit.view.frame import ViewFrame
from gripkit.view.sink import ViewSink

FRAME_TIMEOUT_S = 1.0
"""A Mini delivers a frame every 40 ms; a second without one is a dead sensor."""


def references_of(rig: Rig) -> tuple[np.ndarray | None, ...]:
    """Each sensor's no-contact reference of this run, None for one not taken yet."""
    found: list[np.ndarray | None] = []
    for sensor in rig.sensors:
        try:
            found.append(sensor.reference)
        except SensorError:
            found.append(None)
    return tuple(found)


def watch_rig(rig: Rig, sink: ViewSink, *, duration_s: float | None, reference_frames: int = 10) -> int:
    """Take each sensor's reference (the gels must be untouched now), then show every new pair of frames with both
    openings until `duration_s` of the rig's clock has passed (None: until Ctrl-C). Returns the pairs shown."""
    references = tuple(sensor.capture_reference(reference_frames) for sensor in rig.sensors)
    counters = [-1] * len(rig.sensors)
    start_s = rig.clock.now()
    pairs = 0
    while duration_s is None or rig.clock.now() - start_s < duration_s:
        frames: list[TactileFrame] = []
        for i, sensor in enumerate(rig.sensors):
            frames.append(sensor.read_next(counters[i], FRAME_TIMEOUT_S))
            counters[i] = frames[-1].counter
        openings = tuple(gripper.status().opening_mm for gripper in rig.grippers)
        sink.offer(ViewFrame(pairs, frames[0].timestamp_s, tuple(f.image for f in frames), references, openings))
        pairs += 1
    return pairs


class CollectDisplay:
    """`collect --display`: each recorded pair (`FrameProgress.frames`) to the view, with trial and sub-trial."""

    def __init__(self, rig: Rig, sink: ViewSink) -> None:
        self.rig = rig
        self.sink = sink
        self._index = 0
        self._trial: str | None = None
        self._references: tuple[np.ndarray | None, ...] = ()

    def update(self, progress) -> None:  # noqa: ANN001 - gripkit.collect.runner.FrameProgress
        if not progress.frames:
            return
        if progress.trial != self._trial:  # each trial takes its own references (a driver hands out copies)
            self._trial, self._references = progress.trial, references_of(self.rig)
        note = (f"{progress.trial} sub-trial {progress.sub_trial} frame {progress.frame}: "
                f"agent {progress.active_agent} active")
        self.sink.offer(_frame(self._index, progress.frames, self._references, progress.openings_mm, note))
        self._index += 1


class ControlDisplay:
    """`run-controller --display`: each tick's frames (the loop's `on_frames`) with the measured openings."""

    def __init__(self, rig: Rig, sink: ViewSink) -> None:
        self.rig = rig
        self.sink = sink
        self._references: tuple[np.ndarray | None, ...] | None = None

    def on_frames(self, record, frames: Sequence[TactileFrame]) -> None:  # noqa: ANN001 - TickRecord
        if self._references is None or any(r is None for r in self._references):
            self._references = references_of(self.rig)  # taken once the loop has opened to the start width
        openings = tuple(float(status["opening_mm"]) for status in record.status)
        note = f"tick {record.tick}: {record.phase}"
        self.sink.offer(_frame(record.tick, frames, self._references, openings, note))


def _frame(index: int, frames: Sequence[TactileFrame], references: tuple[np.ndarray | None, ...],
           openings_mm: Sequence[float], note: str) -> ViewFrame:
    return ViewFrame(index, frames[0].timestamp_s, tuple(f.image for f in frames), references,
                     tuple(float(o) for o in openings_mm), note)
