"""Finding GelSight Minis: by serial under /dev/v4l/by-id, never by video index (which changes on replug).

A Mini is a UVC camera (USB 0C45:636D) with two /dev/video nodes, of which only the first streams.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

from gripkit.errors import DeviceNotFound, UsageError

log = logging.getLogger(__name__)

BY_ID_DIR = Path("/dev/v4l/by-id")
SYSFS_VIDEO_DIR = Path("/sys/class/video4linux")
USB_ID = ("0c45", "636d")
"""GelSight Mini's USB vendor and product id."""
SERIAL_PATTERN = re.compile(r"(?<![A-Z0-9])([A-Z0-9]{4}-[A-Z0-9]{4})(?![A-Z0-9])")
STREAM_SUFFIX = "-video-index0"
"""The by-id name of a camera's streaming node; -video-index1 is its metadata node, which never streams."""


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
        node = Path(resolve_link(link))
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


def resolve_link(link: Path) -> str:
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


def serial_from_path(path: Path | None) -> str | None:
    """The serial in a by-id path's name, if it has one."""
    if path is None:
        return None
    found = SERIAL_PATTERN.findall(path.name)
    return found[-1] if found else None
