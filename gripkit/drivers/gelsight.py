"""The GelSight Mini reader: discovery by serial, and a latest-frame reader on OpenCV.

A Mini is a UVC camera (USB 0C45:636D) with two /dev/video nodes, of which only the first streams; its only
mode is MJPG 3280×2464 at 25 fps. The reader opens the stream node by its stable /dev/v4l/by-id path, keeps
only the newest frame in a background thread (no backlog, so no lag), decodes it the SDK's way (BGR→RGB,
crop 15 % per side, resize to 320×240) and stamps it with an injected clock. A sensor that stops delivering
or is unplugged raises `SensorError` naming its serial instead of hanging or returning None.

Decoding an 8 MP JPEG is what limits OpenCV readers to ~15–18 fps on Linux; this reader asks OpenCV for the
raw MJPEG buffer and decodes it at a reduced scale (libjpeg's DCT scaling) that still covers the output size.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..clock import Clock, RealClock
from ..errors import DeviceNotFound, SensorError, UsageError
from .base import TactileFrame, TactileSensor

log = logging.getLogger(__name__)

BY_ID_DIR = Path("/dev/v4l/by-id")
SYSFS_VIDEO_DIR = Path("/sys/class/video4linux")
USB_ID = ("0c45", "636d")
"""GelSight Mini's USB vendor and product id."""
SERIAL_PATTERN = re.compile(r"(?<![A-Z0-9])([A-Z0-9]{4}-[A-Z0-9]{4})(?![A-Z0-9])")
STREAM_SUFFIX = "-video-index0"
"""The by-id name of a camera's streaming node; -video-index1 is its metadata node, which never streams."""
CAPTURE_SIZE = (3280, 2464)
CAPTURE_FPS = 25.0
FRAME_SIZE = (320, 240)
CROP_FRACTION = 0.15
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


# -- discovery ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorInfo:
    """One GelSight Mini on this machine: open it by `path` (stable by-id link), not by video index."""

    serial: str
    path: Path
    device_node: Path
    name: str


def find_sensors(by_id_dir: Path = BY_ID_DIR, *, sysfs_dir: Path = SYSFS_VIDEO_DIR) -> list[SensorInfo]:
    """Every GelSight Mini stream node under `by_id_dir`, sorted by serial (the metadata nodes are skipped)."""
    if not by_id_dir.is_dir():
        return []
    found: dict[str, SensorInfo] = {}
    for link in sorted(by_id_dir.iterdir()):
        if not link.name.endswith(STREAM_SUFFIX):
            continue
        node = Path(_resolve(link))
        label = link.name.removeprefix("usb-").removesuffix(STREAM_SUFFIX)
        sys_name, usb_id = _sysfs_facts(sysfs_dir / node.name)
        if not ("gelsight" in label.lower() or "_".join(USB_ID) in label.lower() or usb_id == USB_ID):
            continue
        serials = SERIAL_PATTERN.findall(label) or SERIAL_PATTERN.findall(sys_name or "")
        if not serials:
            log.warning("GelSight-like camera %s has no serial in its name; skipped", link)
            continue
        info = SensorInfo(serial=serials[-1], path=link, device_node=node, name=sys_name or label.replace("_", " "))
        found.setdefault(info.serial, info)
    return [found[s] for s in sorted(found)]


def find_sensor(serial: str, by_id_dir: Path = BY_ID_DIR, *, sysfs_dir: Path = SYSFS_VIDEO_DIR) -> SensorInfo:
    """The GelSight Mini with this serial; `DeviceNotFound` lists the serials that are there."""
    check_serial(serial)
    sensors = find_sensors(by_id_dir, sysfs_dir=sysfs_dir)
    for info in sensors:
        if info.serial == serial:
            return info
    present = ", ".join(i.serial for i in sensors) or "none"
    raise DeviceNotFound(f"GelSight Mini {serial} not found under {by_id_dir} (sensors found: {present})")


def list_sensors(by_id_dir: Path = BY_ID_DIR, *, sysfs_dir: Path = SYSFS_VIDEO_DIR) -> list[dict[str, str]]:
    """What `gripkit devices` shows for tactile sensors: one row per sensor."""
    return [
        {"serial": i.serial, "path": str(i.path), "device_node": str(i.device_node), "name": i.name}
        for i in find_sensors(by_id_dir, sysfs_dir=sysfs_dir)
    ]


def check_serial(serial: str) -> str:
    """A serial as GelSight prints them (XXXX-XXXX, capitals and digits), or `UsageError`."""
    if not isinstance(serial, str) or not SERIAL_PATTERN.fullmatch(serial):
        raise UsageError(f"{serial!r} is not a GelSight Mini serial (expected XXXX-XXXX, e.g. 2BKH-0QPM)")
    return serial


def _resolve(link: Path) -> str:
    try:
        return str(link.resolve())
    except OSError:  # a link loop: keep the link itself
        return str(link)


def _sysfs_facts(video_dir: Path) -> tuple[str | None, tuple[str, str] | None]:
    """(product name, (vendor, product) USB id) of a video node from sysfs, where it is readable."""
    name = _read_text(video_dir / "name")
    device = video_dir / "device"
    for parent in (device, device / "..", device / ".." / ".."):
        vendor, product = _read_text(parent / "idVendor"), _read_text(parent / "idProduct")
        if vendor and product:
            return name, (vendor.lower(), product.lower())
    return name, None


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8", errors="replace").strip() or None
    except OSError:
        return None


# -- frame sources --------------------------------------------------------------------------------------------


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
        node = Path(_resolve(self.path)).name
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


class FeedSource(FrameSource):
    """Frames handed in as JPEG/MJPEG bytes (tests, replays): the same decode path as a camera's buffer.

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


# -- decoding -------------------------------------------------------------------------------------------------


class FrameDecoder:
    """Raw frame → the SDK's RGB frame: decode, BGR→RGB, crop `crop_fraction` per side, resize to `frame_size`.

    After the first frame has told it the capture size, it decodes JPEGs at the largest libjpeg reduction
    (1/2, 1/4, 1/8) whose crop still covers `frame_size`."""

    _REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))

    def __init__(self, frame_size: tuple[int, int] = FRAME_SIZE, crop_fraction: float = CROP_FRACTION) -> None:
        width, height = int(frame_size[0]), int(frame_size[1])
        if width < 1 or height < 1:
            raise UsageError(f"frame size must be positive, got {frame_size}")
        if not 0 <= crop_fraction < 0.5:
            raise UsageError(f"crop fraction must lie in [0, 0.5), got {crop_fraction}")
        self.frame_size = (width, height)
        self.crop_fraction = float(crop_fraction)
        self._flag = cv2.IMREAD_COLOR

    def decode(self, raw: np.ndarray) -> np.ndarray | None:
        """The RGB frame, or None if `raw` is not a decodable image."""
        if raw.ndim == 1:
            first = self._flag == cv2.IMREAD_COLOR
            bgr = cv2.imdecode(raw, self._flag)
            if bgr is None:
                return None
            if first:
                self._flag = self._reduced_flag(bgr.shape[1], bgr.shape[0])
        elif raw.ndim == 3 and raw.shape[2] == 3:
            bgr = raw
        else:
            return None
        height, width = bgr.shape[:2]
        dy, dx = round(height * self.crop_fraction), round(width * self.crop_fraction)
        cropped = bgr[dy:height - dy, dx:width - dx]
        resized = cv2.resize(cropped, self.frame_size, interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(resized, cv2.COLOR_BGR2RGB)

    def _reduced_flag(self, width: int, height: int) -> int:
        keep = 1 - 2 * self.crop_fraction
        for factor, flag in self._REDUCED:
            if width * keep / factor >= self.frame_size[0] and height * keep / factor >= self.frame_size[1]:
                return flag
        return cv2.IMREAD_COLOR


# -- the reader -----------------------------------------------------------------------------------------------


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
        self.serial = serial or _serial_from_path(self.path) or str(self.path or source.description)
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


def _serial_from_path(path: Path | None) -> str | None:
    if path is None:
        return None
    found = SERIAL_PATTERN.findall(path.name)
    return found[-1] if found else None
