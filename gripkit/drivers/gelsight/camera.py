"""Raw frames from a GelSight Mini's camera: MJPG 3280×2464 at 25 fps through OpenCV, handed over undecoded.

Decoding an 8 MP JPEG is what limits OpenCV readers to ~15–18 fps on Linux, so the source asks OpenCV for
the raw MJPEG buffer and leaves decoding, at a reduced scale, to `FrameDecoder`.
"""

from __future__ import annotations

import logging
import re
import threading
from abc import ABC, abstractmethod
from pathlib import Path

import cv2
import numpy as np

from gripkit.drivers.gelsight.discovery import resolve_link
from gripkit.errors import SensorError

log = logging.getLogger(__name__)

CAPTURE_SIZE = (3280, 2464)
CAPTURE_FPS = 25.0
DEFAULT_CONTROLS: dict[str, float] = {
    # the SDK's 2024 fixed settings (gelsight-mini.md); V4L2's manual auto-exposure mode is 1
    "CAP_PROP_AUTO_EXPOSURE": 1,
    "CAP_PROP_EXPOSURE": 180,
    "CAP_PROP_AUTO_WB": 0,
    "CAP_PROP_WB_TEMPERATURE": 4500,
    "CAP_PROP_GAMMA": 140,
    "CAP_PROP_CONTRAST": 32,
    "CAP_PROP_SATURATION": 64,
}


class FrameSource(ABC):
    """Where raw frames come from: a camera, or bytes handed in. Reads block until the next frame."""

    description: str

    @abstractmethod
    def open(self) -> None:
        """Open the device; raise `SensorError` if it cannot be opened."""

    @abstractmethod
    def read(self) -> np.ndarray | None:
        """The next frame as encoded JPEG bytes (1-D uint8) or a decoded BGR image; None if the read failed."""

    @abstractmethod
    def close(self) -> None:
        """Release the device; a blocked `read` returns."""


class OpenCVSource(FrameSource):
    """A V4L2 camera through OpenCV, asked for MJPG 3280×2464 at 25 fps and its raw (undecoded) buffer.

    `cv2.VideoCapture` is not thread-safe: releasing it while the reader thread is inside `read()` unmaps the
    buffers that read is copying from. `close` therefore waits for a read in progress (a frame period) and,
    if the camera hangs in one, leaves the release to the reader once its read returns.
    """

    RELEASE_WAIT_S = 2.0

    def __init__(
        self,
        path: Path | str,
        *,
        capture_size: tuple[int, int] = CAPTURE_SIZE,
        fps: float = CAPTURE_FPS,
        controls: dict[str, float] | None = None,
    ) -> None:
        self.path = Path(path)
        self.description = str(self.path)
        self._capture_size = capture_size
        self._fps = fps
        self._controls = DEFAULT_CONTROLS if controls is None else controls
        self._capture: cv2.VideoCapture | None = None
        self._in_use = threading.Lock()
        self._release_after_read = False

    def open(self) -> None:
        capture = cv2.VideoCapture(str(self.path), cv2.CAP_V4L2)
        node = Path(resolve_link(self.path)).name
        if not capture.isOpened() and re.fullmatch(r"video\d+", node):
            capture.release()  # some OpenCV builds open V4L2 devices only by index
            capture = cv2.VideoCapture(int(node.removeprefix("video")), cv2.CAP_V4L2)
        if not capture.isOpened():
            capture.release()
            raise SensorError(f"cannot open the camera at {self.path} (unplugged, or in use by another program?)")
        width, height = self._capture_size
        settings = {
            "CAP_PROP_FOURCC": cv2.VideoWriter.fourcc(*"MJPG"),
            "CAP_PROP_FRAME_WIDTH": width,
            "CAP_PROP_FRAME_HEIGHT": height,
            "CAP_PROP_FPS": self._fps,
            "CAP_PROP_BUFFERSIZE": 1,
            "CAP_PROP_CONVERT_RGB": 0,  # hand over the MJPEG buffer: we decode it at a reduced scale
            **self._controls,
        }
        refused = [name for name, value in settings.items() if not _set_property(capture, name, value)]
        if refused:
            log.warning("camera %s refused %s; continuing with its own settings", self.path, ", ".join(refused))
        actual = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        if actual != (width, height) and actual != (0, 0):
            log.warning("camera %s streams %dx%d, not %dx%d", self.path, *actual, width, height)
        with self._in_use:
            self._capture, self._release_after_read = capture, False

    def read(self) -> np.ndarray | None:
        with self._in_use:
            capture = self._capture
            if capture is None:
                return None
            ok, frame = capture.read()
            if self._release_after_read:  # close() gave up waiting for this read: release it now
                self._capture, self._release_after_read = None, False
                capture.release()
                return None
        if not ok or frame is None or frame.size == 0:
            return None
        return frame.reshape(-1) if frame.ndim == 2 and frame.shape[0] == 1 else frame

    def close(self) -> None:
        if not self._in_use.acquire(timeout=self.RELEASE_WAIT_S):
            self._release_after_read = True  # the read in progress releases the camera when it returns
            return
        try:
            capture, self._capture = self._capture, None
        finally:
            self._in_use.release()
        if capture is not None:
            capture.release()


def _set_property(capture: cv2.VideoCapture, name: str, value: float) -> bool:
    prop = getattr(cv2, name, None)
    try:
        return prop is not None and bool(capture.set(prop, float(value)))
    except cv2.error:
        return False
