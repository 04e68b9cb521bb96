"""The GelSight Mini reader: discovery on a by-id tree, and the reader on real JPEG bytes through its decode path."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.drivers.gelsight.decode import FrameDecoder
from gripkit.drivers.gelsight.discovery import find_sensor, find_sensors, list_sensors
from gripkit.drivers.gelsight.sensor import GelSightMini
from gripkit.errors import DeviceNotFound, SensorError, UsageError
from tests.feed_source import FeedSource

SERIAL = "2BKH-0QPM"


def wait_until(condition: Callable[[], bool], what: str, limit_s: float = 10.0) -> None:
    """Wait for the reader thread to catch up (a bound against hanging, not a timing assertion)."""
    give_up = time.monotonic() + limit_s
    while not condition():
        if time.monotonic() > give_up:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.002)


# -- discovery -------------------------------------------------------------------------------------------------


def make_tree(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A fake /dev with video nodes, /dev/v4l/by-id links to them, and a sysfs with USB ids."""
    dev, by_id, sysfs = tmp_path / "dev", tmp_path / "by-id", tmp_path / "sys"
    dev.mkdir()
    by_id.mkdir()
    entries = {
        f"usb-GelSight_GelSight_Mini_R0B_{SERIAL}_{SERIAL}-video-index0": "video0",
        f"usb-GelSight_GelSight_Mini_R0B_{SERIAL}_{SERIAL}-video-index1": "video1",  # metadata node
        "usb-GelSight_GelSight_Mini_R0B_28J3-CWXU_28J3-CWXU-video-index0": "video2",
        "usb-GelSight_GelSight_Mini_R0B_28J3-CWXU_28J3-CWXU-video-index1": "video3",
        "usb-Logitech_HD_Pro_Webcam_C920_AB12-CD34-video-index0": "video4",  # a webcam with a look-alike serial
        "usb-0c45_636d_ZZ99-AA11-video-index0": "video6",  # a Mini whose strings did not read: ids only
        "usb-Sonix_Technology_Co._Camera_XY12-3456-video-index0": "video8",  # a Mini known by sysfs ids
        "usb-Sonix_Technology_Co._Camera_XY12-3456-video-index1": "video9",
    }
    for link, node in entries.items():
        (dev / node).touch()
        os.symlink(dev / node, by_id / link)
    usb = sysfs / "usb-device"
    usb.mkdir(parents=True)
    (usb / "idVendor").write_text("0c45\n")
    (usb / "idProduct").write_text("636d\n")
    for node in ("video8", "video9"):
        (sysfs / node).mkdir()
        (sysfs / node / "name").write_text("GelSight Mini R0B XY12-3456\n")
        interface = usb / f"{node}-interface"
        interface.mkdir()
        os.symlink(interface, sysfs / node / "device")
    return by_id, sysfs, dev


def test_discovery_finds_only_stream_nodes_of_minis(tmp_path: Path) -> None:
    by_id, sysfs, dev = make_tree(tmp_path)
    sensors = find_sensors(by_id, sysfs_dir=sysfs)
    assert [s.serial for s in sensors] == ["28J3-CWXU", SERIAL, "XY12-3456", "ZZ99-AA11"]
    for info in sensors:
        assert info.path.parent == by_id and info.path.name.endswith("-video-index0")
        assert info.device_node.parent == dev
        assert info.device_node.name in {"video0", "video2", "video6", "video8"}  # never a metadata node
    by_serial = {s.serial: s for s in sensors}
    assert by_serial[SERIAL].device_node == dev / "video0"
    assert by_serial["XY12-3456"].name == "GelSight Mini R0B XY12-3456"
    assert "GelSight Mini" in by_serial[SERIAL].name
    rows = list_sensors(by_id, sysfs_dir=sysfs)
    assert rows[1] == {"serial": SERIAL, "path": str(by_serial[SERIAL].path),
                       "device_node": str(dev / "video0"), "name": by_serial[SERIAL].name}


def test_find_sensor_by_serial_and_its_errors(tmp_path: Path) -> None:
    by_id, sysfs, dev = make_tree(tmp_path)
    assert find_sensor(SERIAL, by_id, sysfs_dir=sysfs).device_node == dev / "video0"
    with pytest.raises(DeviceNotFound) as excinfo:
        find_sensor("AAAA-BBBB", by_id, sysfs_dir=sysfs)
    message = str(excinfo.value)
    assert "AAAA-BBBB" in message and SERIAL in message and "28J3-CWXU" in message and "\n" not in message
    with pytest.raises(UsageError, match="not a GelSight Mini serial"):
        find_sensor("webcam", by_id, sysfs_dir=sysfs)
    assert find_sensors(tmp_path / "no-such-dir") == []
    with pytest.raises(DeviceNotFound, match="sensors found: none"):
        find_sensor(SERIAL, tmp_path / "no-such-dir")


def test_reader_opens_by_serial_through_discovery(tmp_path: Path) -> None:
    by_id, _, _ = make_tree(tmp_path)
    sensor = GelSightMini(serial=SERIAL, by_id_dir=by_id)
    assert sensor.serial == SERIAL and sensor.path is not None and sensor.path.parent == by_id
    with pytest.raises(DeviceNotFound, match="AAAA-BBBB"):
        GelSightMini(serial="AAAA-BBBB", by_id_dir=by_id)
    with pytest.raises(UsageError, match="by path or by serial"):
        GelSightMini()


def test_a_node_that_is_not_a_camera_fails_to_start_naming_it(tmp_path: Path) -> None:
    by_id, _, _ = make_tree(tmp_path)
    sensor = GelSightMini(serial=SERIAL, by_id_dir=by_id)
    with pytest.raises(SensorError) as excinfo:
        sensor.start()
    message = str(excinfo.value)
    assert SERIAL in message and "cannot open" in message and "\n" not in message
    sensor.close()


# -- decoding and reading ----------------------------------------------------------------------------------------


def mini_frame(size: tuple[int, int] = (3280, 2464), shade: int = 0) -> tuple[bytes, np.ndarray]:
    """A camera frame as JPEG bytes: teal, a red square in the middle, white in the border the SDK crops off,
    a green bar just inside the crop; plus the BGR image it encodes."""
    width, height = size
    image = np.empty((height, width, 3), np.uint8)
    image[:] = (112 + shade, 105 + shade, 72 + shade)  # BGR of RGB (72, 105, 112)
    border_x, border_y = int(width * 0.1), int(height * 0.1)
    image[:border_y], image[-border_y:], image[:, :border_x], image[:, -border_x:] = 255, 255, 255, 255
    image[:, int(width * 0.155):int(width * 0.17)] = (0, 200, 0)
    image[height // 2 - height // 10:height // 2 + height // 10, width // 2 - width // 10:width // 2 + width // 10] = (
        0, 0, 230)
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return encoded.tobytes(), image


@pytest.fixture(scope="module")
def full_frame() -> tuple[bytes, np.ndarray]:
    return mini_frame()


def check_sdk_frame(rgb: np.ndarray) -> None:
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[120, 160]) == pytest.approx((230, 0, 0), abs=20)  # red stays red: BGR became RGB
    assert tuple(rgb[40, 260]) == pytest.approx((72, 105, 112), abs=8)
    assert rgb[:, 1:4, 1].mean() > 150  # the green bar just inside the crop is at the left edge
    assert rgb.max(axis=2).min() < 250 and not (rgb == 255).all(axis=2).any()  # the white border is cropped off


def test_decoder_follows_the_sdk(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, image = full_frame
    decoder = FrameDecoder()
    raw = np.frombuffer(encoded, np.uint8)
    first = decoder.decode(raw)  # learns the size at full scale
    reduced = decoder.decode(raw)  # then decodes at a reduced scale
    check_sdk_frame(first)
    check_sdk_frame(reduced)
    assert np.abs(first.astype(int) - reduced).mean() < 2.0
    check_sdk_frame(FrameDecoder().decode(image))  # a camera that hands over decoded BGR takes the same path
    assert FrameDecoder().decode(np.frombuffer(b"not a jpeg at all", np.uint8)) is None
    small = FrameDecoder((160, 120), crop_fraction=0.0).decode(np.frombuffer(mini_frame((820, 616))[0], np.uint8))
    assert small.shape == (120, 160, 3) and (small[0, 80] == 255).all()  # no crop: the border shows
    with pytest.raises(UsageError, match="crop"):
        FrameDecoder(crop_fraction=0.6)


def started_reader(
    frames: list[bytes], clock: SimClock | None = None, **kwargs: Any
) -> tuple[GelSightMini, FeedSource]:
    source = FeedSource(frames, description="test feed")
    sensor = GelSightMini(source=source, serial=SERIAL, clock=clock or SimClock(), warmup_frames=2,
                          start_timeout_s=10.0, **kwargs)
    sensor.start()
    return sensor, source


def test_reader_decodes_fed_camera_frames_after_the_warmup(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    dark, _ = mini_frame((820, 616), shade=-60)
    # two dark warm-up frames at a smaller size, as a camera settles; then real ones
    sensor, source = started_reader([dark, dark, encoded])
    try:
        frame = sensor.read_latest()
        assert frame.counter == 1 and frame.serial == SERIAL
        check_sdk_frame(frame.image)
        assert sensor.frames_received == 3
    finally:
        sensor.close()


def test_reader_keeps_only_the_latest_frame(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    clock = SimClock()
    sensor, source = started_reader([encoded] * 3, clock)
    try:
        first = sensor.read_latest()
        for _ in range(4):
            source.feed(encoded)
        wait_until(lambda: sensor.frames_received == 7 and source.pending() == 0, "the fed frames")
        wait_until(lambda: sensor.read_next(first.counter).counter == 5, "the last frame")
        assert sensor.skipped_frames == 3  # frames 2, 3 and 4 were overwritten unread: no backlog, no lag
        assert sensor.dropped_frames == 0  # and none of them was lost
        again = sensor.read_latest()
        assert again.counter == 5 and sensor.duplicate_frames == 1
        with pytest.raises(SensorError, match=SERIAL):
            sensor.read_next(5, timeout_s=0.05)
        source.feed(encoded)
        assert sensor.read_next(5).counter == 6
    finally:
        sensor.close()


def test_read_latest_refuses_a_frame_older_than_a_period(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    clock = SimClock(start_s=100.0)
    sensor, source = started_reader([encoded] * 3, clock)
    try:
        frame = sensor.read_latest()
        assert frame.timestamp_s == 100.0  # stamped by the injected clock
        clock.advance(2 / 25)
        with pytest.raises(SensorError, match=f"{SERIAL}.*no frame within"):
            sensor.read_latest(timeout_s=0.05)
        source.feed(encoded)
        fresh = sensor.read_latest()
        assert fresh.counter == frame.counter + 1 and fresh.timestamp_s == pytest.approx(100.0 + 2 / 25)
    finally:
        sensor.close()


def test_a_stalled_sensor_raises_naming_its_serial(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    sensor, _ = started_reader([encoded] * 3)
    try:
        last = sensor.read_latest()
        with pytest.raises(SensorError) as excinfo:
            sensor.read_next(last.counter, timeout_s=0.05)
        message = str(excinfo.value)
        assert SERIAL in message and "stalled" in message and "\n" not in message
    finally:
        sensor.close()


def test_an_unplugged_sensor_is_reported_not_hung_on(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    sensor, source = started_reader([encoded] * 3, max_failed_reads=5)
    thread = sensor._thread
    assert thread is not None
    source.unplug()
    wait_until(lambda: not thread.is_alive(), "the reader thread to give up")
    for read in (lambda: sensor.read_latest(timeout_s=5.0), lambda: sensor.read_next(0, timeout_s=5.0)):
        with pytest.raises(SensorError) as excinfo:
            read()
        message = str(excinfo.value)
        assert SERIAL in message and "unplugged" in message and "\n" not in message
    sensor.close()
    with pytest.raises(SensorError, match="not started"):
        sensor.read_latest()


def test_corrupt_frames_are_skipped(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    sensor, source = started_reader([encoded] * 3)
    try:
        first = sensor.read_latest()
        source.feed(b"\xff\xd8 truncated")
        source.feed(encoded)
        frame = sensor.read_next(first.counter)
        assert frame.counter == first.counter + 1 and sensor.failed_reads == 1
        check_sdk_frame(frame.image)
    finally:
        sensor.close()


def test_start_without_frames_times_out_and_cleans_up() -> None:
    source = FeedSource(description="silent feed")
    sensor = GelSightMini(source=source, serial=SERIAL, warmup_frames=0, start_timeout_s=0.1)
    with pytest.raises(SensorError) as excinfo:
        sensor.start()
    assert SERIAL in str(excinfo.value) and "no frame" in str(excinfo.value)
    assert sensor._thread is None and threading.active_count() < 50


def test_capture_reference_and_close(full_frame: tuple[bytes, np.ndarray]) -> None:
    encoded, _ = full_frame
    sensor, source = started_reader([encoded] * 3)
    with pytest.raises(SensorError, match="no reference"):
        _ = sensor.reference
    stop = threading.Event()

    def camera() -> None:  # a camera delivering frames while the reference is averaged
        while not stop.is_set():
            if source.pending() == 0:
                source.feed(encoded)
            time.sleep(0.005)

    feeder = threading.Thread(target=camera)
    feeder.start()
    try:
        reference = sensor.capture_reference(frames=3)
    finally:
        stop.set()
        feeder.join()
    check_sdk_frame(reference)
    assert np.array_equal(sensor.reference, reference)
    thread = sensor._thread
    sensor.close()
    assert thread is not None and not thread.is_alive()
    assert sensor.describe()["serial"] == SERIAL


class _ThreadUnsafeCapture:
    """Stands in for `cv2.VideoCapture` on a V4L2 camera (there is none here) to check one contract: the
    capture is never released while a read is inside it (OpenCV would unmap the buffer being copied)."""

    def __init__(self, *_args: object, read_s: float = 0.03) -> None:
        self.read_s = read_s
        self.reading = False
        self.released_during_read = False
        self.released = threading.Event()
        ok, encoded = cv2.imencode(".jpg", np.full((96, 128, 3), 90, np.uint8))
        assert ok
        self.encoded = encoded.reshape(1, -1)

    def isOpened(self) -> bool:
        return True

    def set(self, *_args: object) -> bool:
        return True

    def get(self, _prop: int) -> float:
        return 0.0

    def read(self) -> tuple[bool, np.ndarray]:
        self.reading = True
        time.sleep(self.read_s)
        self.reading = False
        return True, self.encoded

    def release(self) -> None:
        self.released_during_read |= self.reading
        self.released.set()


@pytest.mark.parametrize("read_s", [0.03, 0.5])
def test_closing_never_releases_the_camera_inside_a_read(monkeypatch: pytest.MonkeyPatch, read_s: float) -> None:
    """Normal reads end within a frame: close waits for them. A read that hangs longer than RELEASE_WAIT_S
    (a stalled camera): close returns, and the reader releases the camera when the read comes back."""
    from gripkit.drivers.gelsight import camera as gelsight_camera

    captures: list[_ThreadUnsafeCapture] = []

    def capture(*args: object) -> _ThreadUnsafeCapture:
        captures.append(_ThreadUnsafeCapture(*args, read_s=read_s))
        return captures[-1]

    monkeypatch.setattr(gelsight_camera.cv2, "VideoCapture", capture)
    monkeypatch.setattr(gelsight_camera.OpenCVSource, "RELEASE_WAIT_S", 0.1)
    sensor = GelSightMini("/dev/v4l/by-id/usb-GelSight_Mini_2BKH-0QPM-video-index0", warmup_frames=0,
                          start_timeout_s=5.0)
    sensor.start()
    sensor.read_next(0, timeout_s=5.0)
    sensor.close()
    assert captures[0].released.wait(5.0), "the camera is released, by close or after the hung read"
    assert not captures[0].released_during_read
