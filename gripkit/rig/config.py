"""The rig file: which ports and sensors make up agent 1 and agent 2, their limits and the safe state.

A rig file is TOML. `gripkit devices --write-rig` drafts one from what is plugged in::

    [rig]
    safe_state = "open"            # "hold" keeps the grip on Ctrl-C or a fault, "open" opens slowly

    [agent1.gripper]
    port = "/dev/serial/by-id/usb-FTDI_..."   # or tcp = "192.168.1.10:54321" (UR tool port)
    slave_id = 9
    baud = 115200
    model = "2F-85"
    serial = "GR-0001"             # optional; keys the stored calibration
    min_opening_mm = 6.0           # the sensors' safe minimum: never closer than this
    max_opening_mm = 85.0
    max_speed_mm_s = 50.0
    max_force_pct = 50.0

    [agent1.sensor]
    serial = "28J3-CWXU"

    [agent2.gripper]
    ...
    [agent2.sensor]
    ...

Everything is checked when the file is read; errors name the file and the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripkit.drivers.agents import AGENTS, agent_index, rig_file_section
from gripkit.drivers.base import GripperLimits, SafeState
from gripkit.drivers.endpoints import Endpoint, serial_endpoint, tcp_endpoints
from gripkit.drivers.robotiq.codec import PROFILES, default_limits
from gripkit.errors import ConfigError, LimitError
from gripkit.files.safe_read import MIB, FileKind, load_toml, read_text
from gripkit.params import Param, unknown_key
from gripkit.rig.bus import BAUD as BAUD
from gripkit.rig.bus import MODEL
from gripkit.rig.bus import SLAVE_ID as SLAVE_ID
from gripkit.rig.lift import LiftConfig, parse_lift

DEFAULT_RIG_FILE = Path("gripkit.toml")


_GRIPPER_KEYS = {
    "port", "tcp", "slave_id", "baud", "model", "serial",
    "min_opening_mm", "max_opening_mm", "max_speed_mm_s", "max_force_pct",
}
_SENSOR_KEYS = {"serial", "path"}

_LIMIT = Param(float)


@dataclass(frozen=True)
class GripperConfig:
    """How to reach one gripper and the envelope it must stay in."""

    port: str | None
    tcp: tuple[str, int] | None
    slave_id: int
    baud: int
    model: str
    serial: str | None
    limits: GripperLimits

    @property
    def where(self) -> str:
        """The address as a user would name it in a message."""
        if self.tcp:
            return f"tcp://{self.tcp[0]}:{self.tcp[1]}"
        return str(self.port)

    def endpoints(self) -> frozenset[Endpoint]:
        """What the address reaches, however it is spelled (`gripkit.drivers.endpoints`)."""
        if self.tcp:
            return tcp_endpoints(*self.tcp)
        assert self.port is not None  # a gripper is named by a port or a tcp address
        return serial_endpoint(self.port)

    def shares_link(self, other: GripperConfig) -> bool:
        """Whether both reach the same port or socket, however either is spelled."""
        return bool(self.endpoints() & other.endpoints())

    def is_gripper(self, other: GripperConfig) -> bool:
        """Whether `other` may name this gripper: the same link and slave id, or the same serial. A caller
        that finds a match checks what else the two say (another serial at this address is a contradiction)."""
        if self.serial and other.serial and self.serial == other.serial:
            return True
        return self.slave_id == other.slave_id and self.shares_link(other)


@dataclass(frozen=True)
class SensorConfig:
    """One tactile sensor, found by its serial (or opened by an explicit path)."""

    serial: str
    path: str | None


@dataclass(frozen=True)
class RigConfig:
    """A whole rig in agent order: index 0 is agent 1."""

    source: Path
    safe_state: SafeState
    grippers: tuple[GripperConfig, GripperConfig]
    sensors: tuple[SensorConfig, SensorConfig]
    lift: LiftConfig = field(default_factory=LiftConfig)
    """How this rig lifts the held object before the sub-trials (`gripkit.rig.lift`)."""


RIG_FILE = FileKind("a rig file", MIB, ConfigError)
"""A rig file is a few hundred bytes: a MiB is more than any rig."""


def load_rig_file(path: Path) -> RigConfig:
    """Read and check a rig file; `ConfigError` names the file and key of the first problem."""
    try:
        text = read_text(path, RIG_FILE)  # bounded (a FIFO, /dev/zero, a deep nest refused); TOML is UTF-8
    except FileNotFoundError:
        raise ConfigError(f"rig file {path} does not exist; a rig draft writes one",
                          settings=("a rig draft",)) from None
    except OSError as exc:
        raise ConfigError(f"rig file {path} cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"rig file {path} is not UTF-8 text (byte {exc.start}), so it is not TOML") from None
    try:
        data = load_toml(text, path, RIG_FILE)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"rig file {path} is not valid TOML: {exc}") from None
    return parse_rig(data, path)


def parse_rig(data: dict[str, Any], source: Path) -> RigConfig:
    """Check a parsed rig file; kept apart from reading so tests can build rigs from dicts."""
    agent_sections = [rig_file_section(agent) for agent in AGENTS]
    unknown = set(data) - {"rig", *agent_sections, "lift"}
    if unknown:
        raise ConfigError(unknown_key(str(source), "", sorted(unknown)[0], ["rig", *agent_sections, "lift"]))
    rig = _table(data, "rig", source, required=False)
    _no_unknown(rig, {"safe_state"}, "rig", source)
    safe_text = rig.get("safe_state", "hold")
    try:
        safe_state = SafeState(safe_text)
    except ValueError:
        raise ConfigError(f"{source}: rig.safe_state must be 'hold' or 'open', got {safe_text!r}") from None

    grippers = []
    sensors = []
    for name in agent_sections:
        section = _table(data, name, source)
        _no_unknown(section, {"gripper", "sensor"}, name, source)
        grippers.append(_gripper(_table(section, "gripper", source, f"{name}."), f"{name}.gripper", source))
        sensors.append(_sensor(_table(section, "sensor", source, f"{name}."), f"{name}.sensor", source))

    if grippers[0].shares_link(grippers[1]):
        same = grippers[0].where if grippers[0].where == grippers[1].where else (
            f"{grippers[0].where} and {grippers[1].where}, which reach the same "
            f"{'device' if grippers[0].port else 'socket'}")
        raise ConfigError(
            f"{source}: agent1.gripper and agent2.gripper both use {same}; "
            "each gripper needs its own port (one USB adapter each)"
        )
    if grippers[0].serial and grippers[0].serial == grippers[1].serial:
        raise ConfigError(f"{source}: agent1.gripper and agent2.gripper both name serial {grippers[0].serial}")
    if sensors[0].serial == sensors[1].serial:
        raise ConfigError(f"{source}: agent1.sensor and agent2.sensor both name serial {sensors[0].serial}")
    lift = parse_lift(_table(data, "lift", source, required=False), source)
    return RigConfig(source, safe_state, (grippers[0], grippers[1]), (sensors[0], sensors[1]), lift)


def _table(data: dict[str, Any], key: str, source: Path, prefix: str = "", *, required: bool = True) -> dict:
    value = data.get(key)
    if value is None:
        if required:
            raise ConfigError(f"{source}: missing section [{prefix}{key}]")
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {prefix}{key} must be a table")
    return value


def _no_unknown(table: dict[str, Any], allowed: set[str], where: str, source: Path) -> None:
    unknown = set(table) - allowed
    if unknown:
        raise ConfigError(unknown_key(str(source), f"{where}.", sorted(unknown)[0], sorted(allowed)))


def _number(table: dict[str, Any], key: str, where: str, source: Path, default: float) -> float:
    return _LIMIT.check(table.get(key, default), f"{source}: {where}.{key}", ConfigError)


def _gripper(table: dict[str, Any], where: str, source: Path) -> GripperConfig:
    _no_unknown(table, _GRIPPER_KEYS, where, source)
    model = MODEL.check(table.get("model", MODEL.default), f"{source}: {where}.model", ConfigError)
    port = table.get("port")
    tcp_text = table.get("tcp")
    if (port is None) == (tcp_text is None):
        raise ConfigError(f"{source}: {where} needs exactly one of port = \"/dev/...\" or tcp = \"HOST:PORT\"")
    if port is not None:
        check_device_path(port, f"{source}: {where}.port")
    tcp = None
    if tcp_text is not None:
        tcp = parse_host_port(tcp_text, f"{source}: {where}.tcp")
    serial = table.get("serial")
    if serial is not None and not isinstance(serial, str):
        raise ConfigError(f"{source}: {where}.serial must be a string, got {serial!r}")
    if serial:
        _no_control_characters(serial, f"{source}: {where}.serial", "a serial")
    defaults = default_limits(model)
    stroke = PROFILES[model].stroke_mm
    limits_values = {
        key: _number(table, key, where, source, getattr(defaults, key))
        for key in ("min_opening_mm", "max_opening_mm", "max_speed_mm_s", "max_force_pct")
    }
    if limits_values["max_opening_mm"] > stroke:
        raise ConfigError(
            f"{source}: {where}.max_opening_mm {limits_values['max_opening_mm']:g} exceeds the {model} "
            f"stroke of {stroke:g} mm"
        )
    if limits_values["max_speed_mm_s"] > PROFILES[model].max_speed_mm_s:
        raise ConfigError(
            f"{source}: {where}.max_speed_mm_s {limits_values['max_speed_mm_s']:g} exceeds the {model} "
            f"top speed of {PROFILES[model].max_speed_mm_s:g} mm/s"
        )
    try:
        limits = GripperLimits(**limits_values)
    except LimitError as exc:
        raise ConfigError(f"{source}: {where}: {exc}") from None
    return GripperConfig(
        port=port,
        tcp=tcp,
        slave_id=SLAVE_ID.check(table.get("slave_id", SLAVE_ID.default), f"{source}: {where}.slave_id", ConfigError),
        baud=BAUD.check(table.get("baud", BAUD.default), f"{source}: {where}.baud", ConfigError),
        model=model,
        serial=serial or None,
        limits=limits,
    )


def _sensor(table: dict[str, Any], where: str, source: Path) -> SensorConfig:
    _no_unknown(table, _SENSOR_KEYS, where, source)
    serial = table.get("serial")
    if not isinstance(serial, str) or not serial:
        raise ConfigError(f"{source}: {where}.serial is missing (the sensor's serial, e.g. \"28J3-CWXU\")")
    _no_control_characters(serial, f"{source}: {where}.serial", "a serial")
    path = table.get("path")
    if path is not None:
        check_device_path(path, f"{source}: {where}.path")
    return SensorConfig(serial=serial, path=path)


def check_device_path(text: object, where: str) -> None:
    """A device path is a non-empty string without control characters: a NUL byte would reach the OS as an
    "embedded null byte" ValueError, other control characters are a paste gone wrong."""
    if not isinstance(text, str) or not text:
        raise ConfigError(f"{where} must be a device path, got {text!r}")
    _no_control_characters(text, where, "a device path")


def _no_control_characters(text: str, where: str, what: str) -> None:
    bad = next((c for c in text if ord(c) < 32 or ord(c) == 127), None)
    if bad is not None:
        raise ConfigError(f"{where} {text!r} contains the control character {bad!r}; {what} has none")


def parse_host_port(text: object, where: str) -> tuple[str, int]:
    """'HOST:PORT' → (host, port); `ConfigError` prefixed by `where` otherwise."""
    if isinstance(text, str) and ":" in text:
        host, _, port_text = text.rpartition(":")
        if host and port_text.isdigit() and 0 < int(port_text) < 65536:
            return host, int(port_text)
    raise ConfigError(f"{where} must be 'HOST:PORT', got {text!r}")


def draft_rig_file(gripper_ports: list[str], sensor_serials: list[str], *,
                   drafted_by: str = "gripkit.rig.config") -> str:
    """A rig file to edit, filled with the first two gripper ports and sensors found (placeholders otherwise);
    its header names what drafted it, as the caller says (the command: its command line)."""
    ports = [gripper_ports[i] if i < len(gripper_ports) else f"/dev/SET-ME-agent{i + 1}-port" for i in (0, 1)]
    serials = [sensor_serials[i] if i < len(sensor_serials) else f"XXXX-XXX{i + 1}" for i in (0, 1)]
    lines = [
        f"# gripkit rig file, drafted by {drafted_by}. Check every value before use:",
        "# agent order is fixed by training; agent 1 must be the same physical gripper and sensor every run.",
        "",
        "[rig]",
        'safe_state = "hold"            # "hold" keeps the grip on Ctrl-C or a fault; "open" opens slowly',
    ]
    for agent in AGENTS:
        port = ports[agent_index(agent)]
        unstable = port.startswith("/dev/tty")
        lines += [
            "",
            f"[{rig_file_section(agent)}.gripper]",
            f'port = "{port}"' + ("             # not a stable name: ttyUSB numbers can swap after a reboot; "
                                  "prefer its /dev/serial/by-id link" if unstable else ""),
            "slave_id = 9",
            "baud = 115200",
            'model = "2F-85"',
            "min_opening_mm = 6.0           # the sensors' safe minimum: set it with the sensors mounted",
            "max_opening_mm = 85.0",
            "max_speed_mm_s = 50.0",
            "max_force_pct = 50.0",
            "",
            f"[{rig_file_section(agent)}.sensor]",
            f'serial = "{serials[agent_index(agent)]}"',
        ]
    return "\n".join(lines) + "\n"
