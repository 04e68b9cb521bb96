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
class Step:
    """A fix that is one of gripkit's own steps, as data: the step and the settings it is given, with their
    values, in the library's words, between what to do before and after it. The CLI writes it as the command line
    a user copies (`gripkit.commands.doctor`); `words` reads it without one."""

    step: str
    given: tuple[tuple[str, str], ...] = ()
    before: str = ""
    after: str = ""
    as_root: bool = False

    def words(self) -> str:
        given = ", ".join(f"{setting} {value}" for setting, value in self.given)
        root = " as root" if self.as_root else ""
        return f"{self.before}{self.step}{root}" + (f" ({given})" if given else "") + self.after


@dataclass(frozen=True)
class Check:
    """One line of the report: what was checked, whether it is right, and how to fix it if not. `settings` are
    the settings and steps its detail or fix names (an error's own, or the fix's), for the CLI to add flags to."""

    name: str
    ok: bool
    detail: str
    fix: str | Step = ""
    settings: tuple[str, ...] = ()

    def line(self, detail: str | None = None, fix: str | None = None) -> str:
        """The report's line; the CLI passes the detail and fix it has written its flags and commands into."""
        detail, fix = self._written(detail, fix)
        if self.ok:
            return f"ok       {self.name}: {detail}"
        return f"problem  {self.name}: {detail}" + (f"; fix: {fix}" if fix else "")

    def to_json(self, detail: str | None = None, fix: str | None = None) -> dict[str, object]:
        detail, fix = self._written(detail, fix)
        return {"check": self.name, "ok": self.ok, "detail": detail, "fix": fix or None}

    def _written(self, detail: str | None, fix: str | None) -> tuple[str, str]:
        """The detail and fix as given, else in the library's words."""
        words = self.fix.words() if isinstance(self.fix, Step) else self.fix
        return self.detail if detail is None else detail, words if fix is None else fix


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
                      "plug in the RS-485 adapters (the device listing shows what is there)",
                      settings=("the device listing",))]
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
                                Step("write the udev rules", before=f"echo 1 | sudo tee /sys/bus/usb-serial/devices/"
                                     f"{tty}/latency_timer; for good: ", as_root=True)))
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
        checks = [Check("rig file", False, "not given a rig file and no ./gripkit.toml",
                        Step("list the devices", (("the rig draft's file", "gripkit.toml"),), after=", then edit it"),
                        settings=("a rig file",))]
        return checks + [_any_calibration(store)]
    try:
        rig = load_rig_file(path)
    except GripkitError as exc:
        fix = f"edit {path}" if path.exists() else Step("list the devices", (("the rig draft's file", str(path)),),
                                                          before="check the path, or draft one: ")
        return [Check("rig file", False, str(exc), fix, exc.settings), _any_calibration(store)]
    checks = [Check("rig file", True, f"{path} parses (agent order, limits, safe state {rig.safe_state.value})")]
    for agent, (gripper, sensor) in enumerate(zip(rig.grippers, rig.sensors, strict=True), 1):
        name = f"agent {agent} gripper"
        if gripper.tcp:
            checks.append(Check(name, True, f"{gripper.where} (network: not checked here)"))
        elif os.path.exists(host.under_root(str(gripper.port))):
            checks.append(Check(name, True, f"{gripper.port} is present"))
        else:
            checks.append(Check(name, False, f"{gripper.port} is not present",
                                "plug it in, or correct the port (the device listing shows the adapters)",
                                settings=("the device listing",)))
        where = (("a TCP address", f"{gripper.tcp[0]}:{gripper.tcp[1]}") if gripper.tcp else
                 ("a serial port", str(gripper.port)))
        calibrate = Step("calibrate the gripper", (where,), after=" with empty jaws")
        try:
            calibration = stored_calibration(gripper, store)
        except GripkitError as exc:
            checks.append(Check(f"{name} calibration", False, str(exc), calibrate, exc.settings))
        else:
            checks.append(
                Check(f"{name} calibration", True, f"stored in {store.path}") if calibration else
                Check(f"{name} calibration", False, f"none stored in {store.path} (limits use nominal counts)",
                      calibrate)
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
            checks.append(Check(f"agent {agent} sensor", False, str(exc), "plug it in, or correct its serial",
                                exc.settings))
    return checks


def _any_calibration(store: object) -> Check:
    """Without a rig file there are no grippers to look up: count the entries of the store's file (its format
    is `CalibrationStore`'s: {"version": 1, "grippers": {key: counts}})."""
    from gripkit.drivers.robotiq.calibration import CALIBRATION_FILE
    from gripkit.errors import GripkitError
    from gripkit.files.safe_read import read_json

    path = Path(store.path)  # type: ignore[attr-defined]
    fix = Step("calibrate the gripper", (("a serial port", "PORT"),), after=" with empty jaws")
    removing = Step(fix.step, fix.given, before="remove it, then ", after=fix.after)
    try:
        data = read_json(path, CALIBRATION_FILE)
    except FileNotFoundError:
        return Check("calibrations", False, f"none stored ({path} does not exist)", fix)
    except (OSError, ValueError, GripkitError) as exc:
        return Check("calibrations", False, f"{path} cannot be read ({exc})", removing)
    grippers = data.get("grippers") if isinstance(data, dict) else None
    if not isinstance(grippers, dict):
        return Check("calibrations", False, f"{path} is not a gripkit calibration file", removing)
    if not grippers:
        return Check("calibrations", False, f"none stored in {path}", fix)
    return Check("calibrations", True, f"{len(grippers)} gripper(s) stored in {path}")


def run_checks(host: Host | None = None, rig_file: Path | None = None) -> list[Check]:
    host = host or Host()
    return [*check_groups(host), *check_latency_timers(host), *check_rig_and_calibrations(host, rig_file)]
