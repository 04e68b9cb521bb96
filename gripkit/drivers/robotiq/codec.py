"""Robotiq 2F register codec: pure functions, no I/O.

Packing and unpacking of the command block (registers 1000..) and status block (2000..), the fault table,
the model profiles, unit conversions (counts <-> mm, mm/s <-> rSP, % <-> rFR) and the RTU CRC. The driver
talks through pymodbus; whole RTU frames, which only tests build, are in tests/rtu_frames.py.

Byte 2N of a block is the HIGH byte of register base+N (every reference frame puts byte 0 in the MSB).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from gripkit.drivers.base import GripperLimits
from gripkit.drivers.robotiq.bus import MODELS
from gripkit.errors import LimitError, UsageError

COMMAND_ADDRESS = 1000
STATUS_ADDRESS = 2000
COMMAND_REGISTERS = 3
STATUS_REGISTERS = 3

FC_READ_HOLDING = 0x03
FC_READ_INPUT = 0x04
FC_WRITE_MULTIPLE = 0x10
FC_READ_WRITE = 0x17

GSTA_RESET = 0
GSTA_ACTIVATING = 1
GSTA_ACTIVE = 3

GOBJ_MOVING = 0
GOBJ_CONTACT_OPENING = 1
GOBJ_CONTACT_CLOSING = 2
GOBJ_AT_TARGET = 3

CURRENT_MA_PER_COUNT = 10.0
"""gCU is about 10 mA per count (several public drivers wrongly use 0.1)."""


# --------------------------------------------------------------------------------------------- CRC
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_modbus(data: bytes) -> int:
    """CRC-16/MODBUS (reflected poly 0xA001, init 0xFFFF); sent on the wire low byte first."""
    crc = 0xFFFF
    for byte in data:
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ byte) & 0xFF]
    return crc


def append_crc(frame: bytes) -> bytes:
    """The frame followed by its CRC, low byte first."""
    return frame + crc16_modbus(frame).to_bytes(2, "little")


def check_crc(frame: bytes) -> bool:
    """True when the last two bytes are the CRC of the rest."""
    return len(frame) >= 4 and crc16_modbus(frame[:-2]) == int.from_bytes(frame[-2:], "little")


# ----------------------------------------------------------------------------------- command block
@dataclass(frozen=True)
class Command:
    """The command block (registers 1000-1002) as fields; every field is a byte or a bit."""

    rACT: int = 0
    rGTO: int = 0
    rATR: int = 0
    rARD: int = 0
    rPR: int = 0
    rSP: int = 0
    rFR: int = 0

    def __post_init__(self) -> None:
        for name in ("rACT", "rGTO", "rATR", "rARD"):
            if getattr(self, name) not in (0, 1):
                raise ValueError(f"{name} must be 0 or 1, got {getattr(self, name)}")
        for name in ("rPR", "rSP", "rFR"):
            _check_byte(name, getattr(self, name))


def encode_command(command: Command) -> list[int]:
    """The three command registers (1000, 1001, 1002) for a command."""
    action = command.rACT | command.rGTO << 3 | command.rATR << 4 | command.rARD << 5
    return [action << 8, command.rPR, command.rSP << 8 | command.rFR]


def decode_command(registers: list[int]) -> Command:
    """The command in three registers starting at 1000 (reserved bits are ignored, as the gripper does)."""
    _check_registers(registers, COMMAND_REGISTERS)
    action = registers[0] >> 8
    return Command(
        rACT=action & 1,
        rGTO=action >> 3 & 1,
        rATR=action >> 4 & 1,
        rARD=action >> 5 & 1,
        rPR=registers[1] & 0xFF,
        rSP=registers[2] >> 8,
        rFR=registers[2] & 0xFF,
    )


# ------------------------------------------------------------------------------------ status block
@dataclass(frozen=True)
class Status:
    """The status block (registers 2000-2002) as fields; gFLT is already masked to its low nibble."""

    gACT: int = 0
    gGTO: int = 0
    gSTA: int = 0
    gOBJ: int = 0
    gFLT: int = 0
    kFLT: int = 0
    gPR: int = 0
    gPO: int = 0
    gCU: int = 0

    def __post_init__(self) -> None:
        for name, top in (("gACT", 1), ("gGTO", 1), ("gSTA", 3), ("gOBJ", 3), ("gFLT", 15), ("kFLT", 15)):
            if not 0 <= getattr(self, name) <= top:
                raise ValueError(f"{name} must be 0..{top}, got {getattr(self, name)}")
        for name in ("gPR", "gPO", "gCU"):
            _check_byte(name, getattr(self, name))

    @property
    def current_ma(self) -> float:
        return self.gCU * CURRENT_MA_PER_COUNT


def encode_status(status: Status) -> list[int]:
    """The three status registers (2000, 2001, 2002) for a status."""
    gripper = status.gACT | status.gGTO << 3 | status.gSTA << 4 | status.gOBJ << 6
    fault = status.gFLT | status.kFLT << 4
    return [gripper << 8, fault << 8 | status.gPR, status.gPO << 8 | status.gCU]


def decode_status(registers: list[int]) -> Status:
    """The status in three registers starting at 2000; gFLT masked with 0x0F, kFLT the high nibble."""
    _check_registers(registers, STATUS_REGISTERS)
    gripper = registers[0] >> 8
    fault = registers[1] >> 8
    return Status(
        gACT=gripper & 1,
        gGTO=gripper >> 3 & 1,
        gSTA=gripper >> 4 & 3,
        gOBJ=gripper >> 6 & 3,
        gFLT=fault & 0x0F,
        kFLT=fault >> 4,
        gPR=registers[1] & 0xFF,
        gPO=registers[2] >> 8,
        gCU=registers[2] & 0xFF,
    )


def _check_registers(registers: list[int], count: int) -> None:
    if len(registers) < count:
        raise ValueError(f"need {count} registers, got {len(registers)}")
    for value in registers[:count]:
        if not 0 <= value <= 0xFFFF:
            raise ValueError(f"register value {value} is not 16-bit")


# ------------------------------------------------------------------------------------------ faults
class FaultClass(StrEnum):
    """How serious a gFLT code is: warnings and minor faults clear by themselves, major ones latch."""

    NONE = "none"
    WARNING = "warning"
    MINOR = "minor"
    MAJOR = "major"


_FAULTS: dict[int, tuple[str, FaultClass]] = {
    0x00: ("no fault", FaultClass.NONE),
    0x05: ("action delayed: activation must finish first", FaultClass.WARNING),
    0x07: ("the activation bit must be set before an action", FaultClass.WARNING),
    0x08: ("over temperature (>= 85 C), clears below 80 C", FaultClass.MINOR),
    0x09: ("no communication for at least 1 s", FaultClass.MINOR),
    0x0A: ("under minimum operating voltage", FaultClass.MAJOR),
    0x0B: ("automatic release in progress", FaultClass.MAJOR),
    0x0C: ("internal fault", FaultClass.MAJOR),
    0x0D: ("activation fault", FaultClass.MAJOR),
    0x0E: ("overcurrent", FaultClass.MAJOR),
    0x0F: ("automatic release completed", FaultClass.MAJOR),
}

_CONTROLLER_FAULTS: dict[int, str] = {
    0x04: "no 24 V supply",
    0x05: "no device detected",
    0x09: "communication not ready",
    0x0C: "emergency stop",
    0x0E: "overcurrent",
}


def fault_text(code: int) -> str:
    """What a gFLT code means; unknown codes say so."""
    known = _FAULTS.get(code)
    return known[0] if known else f"unknown fault 0x{code:02X}"


def fault_class(code: int) -> FaultClass:
    """The class of a gFLT code; an unknown code is treated as major (safe side)."""
    known = _FAULTS.get(code)
    return known[1] if known else FaultClass.MAJOR


def is_major_fault(code: int) -> bool:
    return fault_class(code) is FaultClass.MAJOR


def controller_fault_text(code: int) -> str:
    """What a kFLT code (Robotiq Universal Controller only) means; 0 is no fault."""
    if code == 0:
        return "no fault"
    return _CONTROLLER_FAULTS.get(code, f"unknown controller fault 0x{code:02X}")


# --------------------------------------------------------------------------------- model profiles
@dataclass(frozen=True)
class ModelProfile:
    """What a gripper model can physically do; speeds and forces are the ends of the rSP/rFR scales."""

    model: str
    stroke_mm: float
    min_speed_mm_s: float
    max_speed_mm_s: float
    min_force_n: float
    max_force_n: float
    counts_open: int
    counts_closed: int
    counts_tolerance: int
    """How far one unit's calibrated ends may lie from the nominal `counts_open` and `counts_closed`: past that,
    a calibration is not this model's fingers (a blocked gripper, a hand-edited file) and would put every
    opening, limits included, millimetres off."""

    @property
    def open_band(self) -> tuple[int, int]:
        """The position counts a unit of this model may read fully open (empty jaws)."""
        return max(0, self.counts_open - self.counts_tolerance), min(255, self.counts_open + self.counts_tolerance)

    @property
    def closed_band(self) -> tuple[int, int]:
        """The position counts a unit of this model may read fully closed (empty jaws)."""
        return (max(0, self.counts_closed - self.counts_tolerance),
                min(255, self.counts_closed + self.counts_tolerance))


_2F_85, _2F_140 = MODELS
PROFILES: dict[str, ModelProfile] = {
    # counts measured on 2F-85 units (Robotiq knowledge base); the 2F-140 band is uncertain: a wider tolerance.
    _2F_85: ModelProfile(_2F_85, 85.0, 20.0, 150.0, 20.0, 235.0, 3, 230, 15),
    _2F_140: ModelProfile(_2F_140, 140.0, 30.0, 250.0, 10.0, 125.0, 3, 230, 25),
}


def whole_envelope(profile: ModelProfile) -> GripperLimits:
    """Everything the model can do (full stroke, top speed, full force): the limits of a gripper no rig file
    limits, and what calibration needs."""
    return GripperLimits(0.0, profile.stroke_mm, profile.max_speed_mm_s, 100.0)


def model_profile(model: str) -> ModelProfile:
    """The profile of a model name such as "2F-85"; raises `UsageError` naming the known models."""
    try:
        return PROFILES[model.upper()]
    except KeyError:
        known = ", ".join(PROFILES)
        raise UsageError(f"unknown gripper model {model!r}: known models are {known}") from None


# ------------------------------------------------------------------------------------------ units
@dataclass(frozen=True)
class Calibration:
    """The position counts one gripper reads fully open and fully closed with empty jaws."""

    counts_open: int
    counts_closed: int

    def __post_init__(self) -> None:
        if not 0 <= self.counts_open < self.counts_closed <= 255:
            raise UsageError(
                f"calibration needs 0 <= counts_open < counts_closed <= 255, got "
                f"{self.counts_open} and {self.counts_closed}"
            )

    @classmethod
    def default(cls, profile: ModelProfile) -> Calibration:
        return cls(profile.counts_open, profile.counts_closed)


def implausible_calibration(calibration: Calibration, profile: ModelProfile) -> str | None:
    """Why `calibration` cannot be a `profile.model`'s (an end outside the model's band), or None if it can.
    A 2F-85 reads about 3 counts open and 230 closed; 0 and 255 would make `close` report 20 mm while the
    fingers stand at 13 mm, 7 mm past the sensors' limit."""
    (open_low, open_high), (closed_low, closed_high) = profile.open_band, profile.closed_band
    if open_low <= calibration.counts_open <= open_high and closed_low <= calibration.counts_closed <= closed_high:
        return None
    return (
        f"{calibration.counts_open} counts open and {calibration.counts_closed} closed are outside what a "
        f"{profile.model} reads ({open_low}..{open_high} open, {closed_low}..{closed_high} closed)"
    )


def counts_to_opening_mm(counts: float, calibration: Calibration, stroke_mm: float) -> float:
    """Finger opening for a position count, linear between the calibrated ends and clamped to the stroke.

    Linear is an approximation of the finger linkage (about 0.37 mm a count on a 2F-85).
    """
    span = calibration.counts_closed - calibration.counts_open
    opening = stroke_mm * (calibration.counts_closed - counts) / span
    return min(max(opening, 0.0), stroke_mm)


def opening_mm_to_counts(opening_mm: float, calibration: Calibration, stroke_mm: float) -> int:
    """The nearest position request for an opening (0..stroke); raises `LimitError` outside the stroke."""
    if not (math.isfinite(opening_mm) and 0.0 <= opening_mm <= stroke_mm):
        raise LimitError(f"opening {opening_mm} mm is outside the gripper stroke 0..{stroke_mm:g} mm")
    span = calibration.counts_closed - calibration.counts_open
    return round(calibration.counts_closed - opening_mm * span / stroke_mm)


def position_request(
    opening_mm: float, calibration: Calibration, stroke_mm: float, limits: GripperLimits
) -> int | None:
    """The count nearest to `opening_mm` whose opening still lies inside `limits`; None when limits narrower
    than one count leave none inside them. Raises `LimitError` for an opening outside the stroke."""
    counts = opening_mm_to_counts(opening_mm, calibration, stroke_mm)

    def opening(c: int) -> float:
        return counts_to_opening_mm(c, calibration, stroke_mm)

    while counts > 0 and opening(counts) < limits.min_opening_mm:
        counts -= 1
    while counts < 255 and opening(counts) > limits.max_opening_mm:
        counts += 1
    counts = max(0, min(255, counts))
    return counts if limits.min_opening_mm <= opening(counts) <= limits.max_opening_mm else None


def speed_mm_s_to_rsp(speed_mm_s: float, profile: ModelProfile) -> int:
    """rSP for a finger speed, rounded down so the gripper never moves faster than asked.

    rSP 0 is the model's minimum speed, not zero: a slower request raises `LimitError`.
    """
    lo, hi = profile.min_speed_mm_s, profile.max_speed_mm_s
    if not (math.isfinite(speed_mm_s) and lo <= speed_mm_s <= hi):
        raise LimitError(
            f"speed {speed_mm_s} mm/s is outside what a {profile.model} can do ({lo:g}..{hi:g} mm/s)"
        )
    return min(255, math.floor((speed_mm_s - lo) * 255 / (hi - lo) + 1e-9))


def rsp_to_speed_mm_s(rsp: int, profile: ModelProfile) -> float:
    """Finger speed for an rSP byte."""
    _check_byte("rSP", rsp)
    return profile.min_speed_mm_s + rsp * (profile.max_speed_mm_s - profile.min_speed_mm_s) / 255


def force_pct_to_rfr(force_pct: float) -> int:
    """rFR for a force setting in percent, rounded down so the gripper never squeezes harder than asked."""
    if not (math.isfinite(force_pct) and 0.0 <= force_pct <= 100.0):
        raise LimitError(f"force {force_pct} % is outside 0..100 %")
    return min(255, math.floor(force_pct * 255 / 100 + 1e-9))


def rfr_to_force_pct(rfr: int) -> float:
    """Force setting in percent for an rFR byte."""
    _check_byte("rFR", rfr)
    return rfr * 100 / 255


def rfr_to_force_n(rfr: int, profile: ModelProfile) -> float:
    """The nominal grip-force limit for an rFR byte (real grip force also depends on speed, fingers and
    object)."""
    _check_byte("rFR", rfr)
    return profile.min_force_n + rfr * (profile.max_force_n - profile.min_force_n) / 255


def _check_byte(name: str, value: int) -> None:
    if not 0 <= value <= 255:
        raise ValueError(f"{name} must be a byte 0..255, got {value}")


def default_limits(model: str) -> GripperLimits:
    """Conservative limits for a model: full stroke, a third of the top speed, half force."""
    return GripperLimits(
        min_opening_mm=0.0,
        max_opening_mm=PROFILES[model].stroke_mm,
        max_speed_mm_s=PROFILES[model].max_speed_mm_s / 3,
        max_force_pct=50.0,
    )
