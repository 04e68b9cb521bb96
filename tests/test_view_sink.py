"""The sink between a working thread, the viewer and the recording: `offer` never waits for a stuck viewer (its
oldest waiting frame is dropped and counted), a recording keeps every frame (the producer waits where it may, a
real rig's routine never does and is told what was left out), and a failure is reported once at the end."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from gripkit.view.frame import DIFFERENCE_GAIN, FrameRate, ViewFrame, difference_image
from gripkit.view.sink import QUEUE_FRAMES, ViewSink, ViewStreamError


class HeldWriter:
    """A viewer that shows nothing until released: what a stalled network link or a slow encoder looks like."""

    def __init__(self, fail_on: int | None = None) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()
        self.shown: list[int] = []
        self.closed = False
        self.fail_on = fail_on

    def write(self, frame: ViewFrame) -> None:
        self.entered.set()
        self.release.wait(10)
        if frame.index == self.fail_on:
            raise OSError(28, "No space left on device")
        self.shown.append(frame.index)

    def close(self) -> None:
        self.closed = True


def frame(index: int) -> ViewFrame:
    image = np.zeros((2, 2, 3), np.uint8)
    return ViewFrame(index, index * 0.04, (image, image), (None, None), (10.0, 10.0))


def test_a_stuck_viewer_never_blocks_offer_and_loses_the_oldest_frames() -> None:
    writer = HeldWriter()
    sink = ViewSink(live=writer)
    sink.offer(frame(0))
    assert writer.entered.wait(5)  # frame 0 is being shown, and the viewer is stuck in it
    for index in range(1, 21):
        sink.offer(frame(index))  # returns at once: a blocking offer would hang this test
    assert sink.offered == 21 and sink.live.counts().left_out == 20 - QUEUE_FRAMES
    writer.release.set()
    sink.close()
    assert writer.shown == [0, *range(21 - QUEUE_FRAMES, 21)]  # the newest frames reach the viewer
    assert writer.closed and sink.live.counts().written == 1 + QUEUE_FRAMES
    assert sink.summary() == (f"{1 + QUEUE_FRAMES} frame(s) shown in the live view, {20 - QUEUE_FRAMES} skipped "
                              f"(the viewer fell behind; a live view shows the newest)")


def test_a_recording_that_may_wait_keeps_every_frame_and_holds_the_producer() -> None:
    """`gripkit view --save` and a simulated rig: the file is complete however slow it is written."""
    writer = HeldWriter()
    sink = ViewSink(record=writer, record_may_wait=True, record_backlog=2)
    producer = threading.Thread(target=lambda: [sink.offer(frame(i)) for i in range(10)])
    producer.start()
    assert writer.entered.wait(5)
    producer.join(0.3)
    assert producer.is_alive() and sink.offered <= 4, "the producer waits for room instead of dropping"
    writer.release.set()
    producer.join(10)
    sink.close()
    assert writer.shown == list(range(10)) and sink.record.counts().left_out == 0
    assert sink.summary(recorded_to="v.rrd") == "10 frame(s) recorded to v.rrd"


def test_a_real_rigs_recording_never_holds_the_routine_and_says_what_it_left_out() -> None:
    writer = HeldWriter()
    sink = ViewSink(record=writer, record_may_wait=False, record_backlog=3)
    sink.offer(frame(0))
    assert writer.entered.wait(5)
    for index in range(1, 11):
        sink.offer(frame(index))  # never waits: a blocking offer would hang this test
    writer.release.set()
    sink.close()
    assert writer.shown == [0, 8, 9, 10]
    assert sink.summary(recorded_to="r.rrd") == ("4 frame(s) recorded to r.rrd, 7 of 11 left out (writing fell "
                                                 "behind the rig, which does not wait for a disk)")


def test_a_stuck_viewer_costs_the_recording_nothing() -> None:
    live, record = HeldWriter(), HeldWriter()
    record.release.set()
    sink = ViewSink(live=live, record=record, record_may_wait=True)
    for index in range(30):
        sink.offer(frame(index))
    live.release.set()
    sink.close()
    assert record.shown == list(range(30)) and len(live.shown) < 30
    summary = sink.summary(recorded_to="both.rrd", shown_in="the rerun viewer")
    assert summary.startswith("30 frame(s) recorded to both.rrd; ") and "shown in the rerun viewer" in summary


def test_a_failing_viewer_is_reported_at_close_and_stops_taking_frames() -> None:
    writer = HeldWriter(fail_on=1)
    writer.release.set()
    sink = ViewSink(record=writer, record_may_wait=True)
    sink.offer(frame(0))
    sink.offer(frame(1))
    while sink.record._thread.is_alive():  # the drain thread ends on the failure
        sink.record._thread.join(0.01)
    sink.offer(frame(2))  # a producer waiting on a failed recording would hang here
    with pytest.raises(ViewStreamError, match=r"the recording stopped after 1 frame\(s\): .*No space left on device"):
        sink.close()
    assert writer.shown == [0] and sink.record.counts().left_out == 2 and writer.closed


def test_the_run_error_wins_over_a_viewer_error() -> None:
    writer = HeldWriter(fail_on=0)
    writer.release.set()
    with pytest.raises(KeyError), ViewSink(live=writer) as sink:
        sink.offer(frame(0))
        raise KeyError("the run's own failure")


def test_difference_is_amplified_clipped_and_needs_a_matching_reference() -> None:
    reference = np.full((2, 2, 3), 100, np.uint8)
    image = reference.copy()
    image[0, 0] = (103, 97, 200)
    diff = difference_image(image, reference)
    assert diff is not None and diff.dtype == np.uint8
    assert diff[0, 0].tolist() == [3 * DIFFERENCE_GAIN, 3 * DIFFERENCE_GAIN, 255] and not diff[1:].any()
    assert difference_image(image, None) is None
    assert difference_image(image, np.zeros((3, 2, 3), np.uint8)) is None


def test_frame_rate_over_a_window_restarts_on_a_new_clock() -> None:
    rate = FrameRate(window=5)
    assert rate.add(0.0) == 0.0
    for i in range(1, 10):
        measured = rate.add(i * 0.04)
    assert measured == pytest.approx(25.0)
    assert rate.add(None) == pytest.approx(25.0)  # a frame without a timestamp changes nothing
    assert rate.add(0.0) == 0.0  # time went back: a new trial, counted afresh
