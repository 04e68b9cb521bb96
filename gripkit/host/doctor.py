"""`gripkit doctor`: the set-up a rig needs, checked one line at a time, each problem with its fix.

What is checked is what has cost a lab a day before: a user outside `dialout` or `video` (ports and cameras
refuse to open), an FTDI latency timer left at 16 ms (every exchange three times slower), a gripper never
calibrated (its millimetre limits are then nominal), and a rig file that does not parse or names devices that
are not plugged in. Every place looked at is a field of `Host`, so tests point the checks at a fake /sys and
/dev tree and a fake group list; the defaults are the real machine.
"""

from __future__ import annotations

import grp
import os
from dataclasses import dataclass, field
from pathlib import Path

GROUPS = {"dialout": "the grippers' serial ports", "video": "the GelSight Minis' cameras"}


@dataclass(frozen=True)
class Check:
    """One line of the report: what was checked, whether it is right, and how to fix it if not."""

    name: str
    ok: bool
    detail: str
    fix: str = ""

    def line(self) -> str:
        if self.ok:
            return f"ok       {self.name}: {self.detail}"
        return f"problem  {self.name}: {self.detail}" + (f"; fix: {self.fix}" if self.fix else "")

    def to_json(self) -> dict[str, object]:
        return {"check": self.name, "ok": self.ok, "detail": self.detail, "fix": self.fix or None}


def _session_groups() -> frozenset[str]:
    names = set()
    for gid in {os.getgid(), *os.getgroups()}:
        try:
            names.add(grp.getgrgid(gid).gr_name)
        except KeyError:
            pass
    return frozenset(names)


@dataclass(frozen=True)
class Host:
    """Where the checks look. `root` prefixes /sys and /dev (and the device paths a rig file names)."""

    root: Path = Path("/")
    groups: frozenset[str] = field(default_factory=_session_groups)
    root_user: bool = field(default_factory=lambda: os.geteuid() == 0)
    calibration_file: Path | None = None
    """None: where `gripkit gripper calibrate` stores them ($GRIPKIT_CALIBRATION or ~/.config/gripkit)."""

    def under_root(self, path: str | Path) -> Path:
        path = Path(path)
        return self.root / path.relative_to("/") if path.is_absolute() else path


def check_groups(host: Host) -> list[Check]:
    checks = []
    for group, why in GROUPS.items():
        if group in host.groups:
            checks.append(Check(f"group {group}", True, f"member ({why})"))
        elif host.root_user:
            checks.append(Check(f"group {group}", True, f"running as root ({why} open anyway)"))
        else:
            checks.append(Check(f"group {group}", False, f"not a member, so {why} refuse to open",
                                f"sudo usermod -aG {group} $USER, then log out and in"))
    return checks


def check_latency_timers(host: Host) -> list[Check]:
    """Every usb-serial tty with a latency timer (the FTDI ones) at 1 ms."""
    devices = host.under_root("/sys/bus/usb-serial/devices")
    timers = sorted(devices.glob("*/latency_timer")) if devices.is_dir() else []
    if not timers:
        return [Check("FTDI adapters", False, f"none found under {devices}",
                      "plug in the RS-485 adapters (`gripkit devices` lists what is there)")]
    checks = []
    for timer in timers:
        tty = timer.parent.name
        try:
            value = int(timer.read_text().strip())
        except (OSError, ValueError) as exc:
            checks.append(Check(f"{tty} latency timer", False, f"cannot be read ({exc})", "replug the adapter"))
            continue
        if value <= 1:
            checks.append(Check(f"{tty} latency timer", True, f"{value} ms"))
        else:
            checks.append(Check(f"{tty} latency timer", False, f"{value} ms, every exchange ~3x slower",
                                f"echo 1 | sudo tee /sys/bus/usb-serial/devices/{tty}/latency_timer; for good: "
                                "sudo gripkit setup udev"))
    return checks


def check_rig_and_calibrations(host: Host, rig_file: Path | None) -> list[Check]:
    """The rig file (given, else ./gripkit.toml), its devices, and each of its grippers' stored calibration;
    without a rig file, whether any calibration is stored at all."""
    from gripkit.drivers.gelsight.sensor import find_sensor
    from gripkit.drivers.robotiq.driver import CalibrationStore
    from gripkit.errors import GripkitError
    from gripkit.rig.assembly import stored_calibration
    from gripkit.rig.config import load_rig_file

    store = CalibrationStore(host.calibration_file)
    path = rig_file or Path("gripkit.toml")
    if rig_file is None and not path.exists():
        checks = [Check("rig file", False, "no --rig given and no ./gripkit.toml",
                        "gripkit devices --write-rig gripkit.toml, then edit it")]
        return checks + [_any_calibration(store)]
    try:
        rig = load_rig_file(path)
    except GripkitError as exc:
        fix = f"edit {path}" if path.exists() else f"check the path, or draft one: gripkit devices --write-rig {path}"
        return [Check("rig file", False, str(exc), fix), _any_calibration(store)]
    checks = [Check("rig file", True, f"{path} parses (agent order, limits, safe state {rig.safe_state.value})")]
    for agent, (gripper, sensor) in enumerate(zip(rig.grippers, rig.sensors, strict=True), 1):
        name = f"agent {agent} gripper"
        if gripper.tcp:
            checks.append(Check(name, True, f"{gripper.where} (network: not checked here)"))
        elif os.path.exists(host.under_root(str(gripper.port))):
            checks.append(Check(name, True, f"{gripper.port} is present"))
        else:
            checks.append(Check(name, False, f"{gripper.port} is not present",
                                "plug it in, or correct the port (`gripkit devices` lists the adapters)"))
        try:
            calibration = stored_calibration(gripper, store)
        except GripkitError as exc:
            checks.append(Check(f"{name} calibration", False, str(exc), "gripkit gripper calibrate --rig ..."))
        else:
            where = f"--tcp {gripper.tcp[0]}:{gripper.tcp[1]}" if gripper.tcp else f"--port {gripper.port}"
            checks.append(
                Check(f"{name} calibration", True, f"stored in {store.path}") if calibration else
                Check(f"{name} calibration", False, f"none stored in {store.path} (limits use nominal counts)",
                      f"gripkit gripper calibrate {where} with empty jaws")
            )
        if sensor.path is not None:
            present = os.path.exists(host.under_root(sensor.path))
            detail = f"{sensor.path} is present" if present else f"{sensor.path} is not present"
            checks.append(Check(f"agent {agent} sensor", present, detail, "" if present else "plug it in"))
            continue
        try:
            info = find_sensor(sensor.serial, host.under_root("/dev/v4l/by-id"),
                               sysfs_dir=host.under_root("/sys/class/video4linux"))
            checks.append(Check(f"agent {agent} sensor", True, f"GelSight Mini {sensor.serial} at {info.path}"))
        except GripkitError as exc:
            checks.append(Check(f"agent {agent} sensor", False, str(exc), "plug it in, or correct its serial"))
    return checks


def _any_calibration(store: object) -> Check:
    """Without a rig file there are no grippers to look up: count the entries of the store's file (its format
    is `CalibrationStore`'s: {"version": 1, "grippers": {key: counts}})."""
    from gripkit.drivers.robotiq.calibration import CALIBRATION_FILE
    from gripkit.errors import GripkitError
    from gripkit.files.safe_read import read_json

    path = Path(store.path)  # type: ignore[attr-defined]
    fix = "gripkit gripper calibrate --port PORT with empty jaws"
    try:
        data = read_json(path, CALIBRATION_FILE)
    except FileNotFoundError:
        return Check("calibrations", False, f"none stored ({path} does not exist)", fix)
    except (OSError, ValueError, GripkitError) as exc:
        return Check("calibrations", False, f"{path} cannot be read ({exc})", f"remove it, then {fix}")
    grippers = data.get("grippers") if isinstance(data, dict) else None
    if not isinstance(grippers, dict):
        return Check("calibrations", False, f"{path} is not a gripkit calibration file", f"remove it, then {fix}")
    if not grippers:
        return Check("calibrations", False, f"none stored in {path}", fix)
    return Check("calibrations", True, f"{len(grippers)} gripper(s) stored in {path}")


def run_checks(host: Host | None = None, rig_file: Path | None = None) -> list[Check]:
    host = host or Host()
    return [*check_groups(host), *check_latency_timers(host), *check_rig_and_calibrations(host, rig_file)]
