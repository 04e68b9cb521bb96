"""The udev rules a rig needs (`gripkit setup udev`), written from what is plugged in.

Two jobs, both things the kernel forgets at every replug or boot: the FTDI latency timer (16 ms by default,
which roughly triples every Modbus exchange, so it is set to 1 ms as each adapter arrives), and names that do
not move. `ttyUSBn` and `videoN` follow enumeration order; udev's by-id names are stable but long, so each
adapter gets `/dev/gripkit-gripper-<its USB serial>` and each Mini's streaming node (never its metadata node)
`/dev/gripkit-mini-<its serial>`. The rules match what the kernel reports for the devices found now: an
adapter by its USB serial attribute, a Mini by the ID_SERIAL its by-id link was named from.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from gripkit.drivers.serial_ports import UDEV_RULE as LATENCY_RULE
from gripkit.errors import UsageError
from gripkit.files.atomic import write_text

RULES_FILE = Path("/etc/udev/rules.d/99-gripkit.rules")
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""What may go into a rule's match string and a /dev name: no quotes, globs, slashes or spaces."""
RELOAD = "sudo udevadm control --reload-rules && sudo udevadm trigger"


def gripper_link(serial: str) -> str:
    return f"/dev/gripkit-gripper-{serial}"


def sensor_link(serial: str) -> str:
    return f"/dev/gripkit-mini-{serial}"


def udev_rules(adapters: Sequence[tuple[str, str]], sensors: Sequence[tuple[str, str]], *,
               written_by: str = "gripkit.host.udev") -> str:
    """The rules file: the latency rule, then one link rule per adapter (path, USB serial) and per sensor
    (GelSight serial, by-id link path). A device whose name udev could not match safely is left out, with a
    comment saying which. Its header names what wrote it, as the caller says (the command: its command line)."""
    lines = [
        f"# gripkit: udev rules for a bi-manual Robotiq 2F + GelSight Mini rig (written by {written_by}).",
        f"# Load them: {RELOAD} (or replug the adapters and sensors).",
        "",
        "# FTDI adapters (Robotiq's is an FT-X, 0403:6015): latency timer 1 ms instead of 16 ms.",
        LATENCY_RULE,
    ]
    lines += _section("# Grippers: a stable name per RS-485 adapter, by its USB serial.",
                      [_adapter_rule(path, serial) for path, serial in adapters],
                      "# (no FTDI adapter was plugged in: plug them in and write the rules again)")
    lines += _section("# GelSight Minis: a stable name per sensor's streaming node (video index 0, not the metadata "
                      "node).",
                      [_sensor_rule(serial, link) for serial, link in sensors],
                      "# (no GelSight Mini was plugged in: plug them in and write the rules again)")
    return "\n".join(lines) + "\n"



def _section(title: str, rules: list[str], if_none: str) -> list[str]:
    """A blank line, the section's comment, then its rules (or the note that nothing of its kind was plugged in)."""
    return ["", title, *(rules or [if_none])]


def _adapter_rule(path: str, serial: str) -> str:
    """The link rule of one RS-485 adapter, or the comment saying why it is left out."""
    if SAFE_NAME.fullmatch(serial or ""):
        return (f'SUBSYSTEM=="tty", ATTRS{{idVendor}}=="0403", ATTRS{{serial}}=="{serial}", '
                f'SYMLINK+="{gripper_link(serial).removeprefix("/dev/")}"')
    return f"# skipped {path}: its USB serial {serial!r} cannot be matched safely"


def _sensor_rule(serial: str, link: str) -> str:
    """The link rule of one GelSight Mini's streaming node, or the comment saying why it is left out."""
    id_serial = Path(link).name.removeprefix("usb-").removesuffix("-video-index0")
    if SAFE_NAME.fullmatch(serial) and SAFE_NAME.fullmatch(id_serial):
        return (f'SUBSYSTEM=="video4linux", ENV{{ID_SERIAL}}=="{id_serial}", ATTR{{index}}=="0", '
                f'SYMLINK+="{sensor_link(serial).removeprefix("/dev/")}"')
    return f"# skipped sensor {serial}: its by-id name {Path(link).name!r} cannot be matched safely"

def discovered(sysfs_root: Path = Path("/sys"), dev_root: Path = Path("/dev"), *,
               written_by: str = "gripkit.host.udev") -> str:
    """The rules for what is plugged in now (`udev_rules`); the roots are parameters so tests can use a fake tree."""
    from gripkit.drivers.gelsight.sensor import find_sensors
    from gripkit.drivers.serial_ports import list_serial_ports

    adapters = [(p.path, p.serial_number or "") for p in list_serial_ports(sysfs_root) if p.is_ftdi]
    sensors = find_sensors(dev_root / "v4l" / "by-id", sysfs_dir=sysfs_root / "class" / "video4linux")
    return udev_rules(adapters, [(s.serial, str(s.path)) for s in sensors], written_by=written_by)


def check_rules_path(path: Path, *, euid: int | None = None) -> None:
    """The system's rules folder needs root, which is said in one line with both ways out (sudo, or another
    file) rather than as a permission traceback."""
    euid = os.geteuid() if euid is None else euid
    needs_root = path.resolve().is_relative_to("/etc")
    if needs_root and euid != 0:
        raise UsageError(f"writing {path} needs root: rerun with sudo or write the rules elsewhere",
                         settings=("write the rules elsewhere",))


def write_rules(text: str, path: Path, *, force: bool, euid: int | None = None) -> None:
    """Write the rules file atomically, replacing one there only with `force` (the command checks its output
    file first, in its own words)."""
    check_rules_path(path, euid=euid)
    if path.parent.is_dir() and not os.access(path.parent, os.W_OK):  # no temporary file could be made beside it
        raise UsageError(f"cannot write {path}: permission denied; rerun with sudo or write the rules elsewhere",
                         settings=("write the rules elsewhere",))
    write_text(path, text, overwrite=force, error=UsageError)
