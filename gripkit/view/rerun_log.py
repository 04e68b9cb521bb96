"""The rerun side of the view: the stream to a file, a viewer elsewhere or one spawned here; the layout (the two
sensors side by side, each over its difference from the reference; the openings and the frame rate below); and
one `write` per frame. The only module in gripkit that imports rerun (the `view` extra).

Entity paths, which the tests and a user's own queries read: `agentN/tactile`, `agentN/difference` (images,
JPEG), `agentN` (static: the sensor's serial), `openings_mm/agentN` and `rate_hz` (scalars), `status` (text);
timelines `sensor_time` (the sensors' timestamps) and `frame` (the frame's number).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from gripkit.errors import DataError, DeviceError, UsageError
from gripkit.view.frame import FrameRate, ViewFrame, difference_image
from gripkit.view.target import DEFAULT_VIEWER_URL, ViewTarget, viewer_program

APPLICATION_ID = "gripkit"
JPEG_QUALITY = 90
"""Raw frames would be ~23 MB/s in an .rrd (four 320x240 RGB images at 25 Hz); JPEG at 90 keeps the gel's
texture and takes about 1.4 MB/s (measured on the simulated rig's frames)."""


def require_rerun():  # noqa: ANN201 - the rerun module
    """The rerun SDK, or one line saying how to install it. Its own log lines are silenced (unless RUST_LOG asks
    for them): gripkit reports a failed stream in its one line."""
    os.environ.setdefault("RUST_LOG", "off")
    try:
        import rerun
    except ImportError:
        raise UsageError("the live view needs the rerun SDK: pip install 'gripkit[view]'") from None
    return rerun


def agent_label(agent: int, serial: str) -> str:
    return f"agent {agent} · sensor {serial}"


class RerunWriter:
    """Logs `ViewFrame`s to one rerun recording; made by `open_writer`."""

    def __init__(self, stream, serials: Sequence[str]) -> None:  # noqa: ANN001 - rerun.RecordingStream
        self._rr = require_rerun()
        self._stream = stream
        self._rate = FrameRate()
        for agent, serial in enumerate(serials, start=1):
            stream.log(f"agent{agent}", self._rr.AnyValues(serial=serial, label=agent_label(agent, serial)),
                       static=True)

    def write(self, frame: ViewFrame) -> None:
        rr, stream = self._rr, self._stream
        stream.set_time("frame", sequence=frame.index)
        if frame.time_s is not None:
            stream.set_time("sensor_time", duration=frame.time_s)
        else:  # not the previous frame's time: a frame without a timestamp is placed by its number only
            stream.disable_timeline("sensor_time")
        for agent, (image, reference) in enumerate(zip(frame.images, frame.references, strict=True), start=1):
            stream.log(f"agent{agent}/tactile", rr.Image(image).compress(jpeg_quality=JPEG_QUALITY))
            diff = difference_image(image, reference)
            if diff is not None:
                stream.log(f"agent{agent}/difference", rr.Image(diff).compress(jpeg_quality=JPEG_QUALITY))
        for agent, opening in enumerate(frame.openings_mm, start=1):
            stream.log(f"openings_mm/agent{agent}", rr.Scalars(opening))
        rate = self._rate.add(frame.time_s) if frame.rate_hz is None else frame.rate_hz
        stream.log("rate_hz", rr.Scalars(rate))
        if frame.note:
            stream.log("status", rr.TextLog(frame.note))

    def close(self) -> None:
        self._stream.flush()
        self._stream.disconnect()


def blueprint(serials: Sequence[str]):  # noqa: ANN201 - rerun.blueprint.Blueprint
    """The sensors side by side (each frame over its difference), openings and rate beneath."""
    import rerun.blueprint as rrb

    columns = [
        rrb.Vertical(
            rrb.Spatial2DView(origin=f"agent{agent}/tactile", name=agent_label(agent, serial)),
            rrb.Spatial2DView(origin=f"agent{agent}/difference", name=f"agent {agent}: difference from reference"),
        )
        for agent, serial in enumerate(serials, start=1)
    ]
    plots = rrb.Horizontal(
        rrb.TimeSeriesView(origin="openings_mm", name="openings (mm)"),
        rrb.TimeSeriesView(origin="rate_hz", name="frame rate (Hz)"),
        rrb.TextLogView(origin="status", name="status"),
    )
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*columns), plots, row_shares=[3, 1]), collapse_panels=True)


def open_writer(target: ViewTarget, serials: Sequence[str], *, recording_name: str,
                recording_id: str | None = None) -> RerunWriter:
    """A recording streamed where `target` says, with the layout sent first; a file that cannot be created or a
    viewer that cannot be started is one line. Two writers given one `recording_id` (the live view and its
    file) are one recording to a viewer that opens both."""
    rr = require_rerun()
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    sinks = []
    if target.connect is not None:
        sinks.append(rr.GrpcSink(target.connect))
    if target.spawn:
        from rerun.sinks import spawn

        try:
            spawn(connect=False, executable_path=viewer_program(), recording=stream)
        except (RuntimeError, OSError) as exc:
            raise DeviceError(f"cannot start the rerun viewer: {_first_line(exc)}") from None
        sinks.append(rr.GrpcSink(DEFAULT_VIEWER_URL))
    if target.save is not None:
        sinks.append(rr.FileSink(str(target.save)))
    try:
        stream.set_sinks(*sinks)
    except (RuntimeError, OSError) as exc:
        raise DataError(f"{target.save}: cannot be created ({_first_line(exc)})") from None
    stream.send_recording_name(recording_name)
    stream.send_blueprint(blueprint(serials))
    return RerunWriter(stream, serials)


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__
