"""The Robotiq 2F-85 / 2F-140 driver: `RobotiqGripper` on pymodbus, over RS-485 or TCP with RTU framing.

What it does carefully (after Robotiq's own SDK and the manuals):
- Connecting reads the status first and seeds the command image from it, so a host restart neither resets
  nor moves the gripper. A port where nothing answers raises `DeviceTimeout` naming port, baud and slave id.
- `activate()` leaves an active gripper alone, refuses a latched major fault unless asked to reset, and
  otherwise does the reset handshake (rACT 0, wait gACT 0, rACT 1, wait gSTA 3).
- `move()` is one FC23 exchange (write the command, read the status) after checking the limits; nothing is
  sent when a value is out of range. `wait_motion()` trusts gOBJ only once gPR echoes the rPR we sent.
- `stop()` keeps the grip: with the fingers in contact it leaves the command as it is (the gripper keeps
  squeezing at its force setting); otherwise it clears rGTO so the fingers halt where they are.
  It never opens.
- Every exchange has a bounded number of attempts; three failed exchanges in a row mark the link faulted
  (`link_state`), and the next exchange reopens the transport. One good exchange makes it operational again
  (`link.py`; the transports and why one failed to open are in `transport.py`).
- All waiting goes through the injected clock, so a `SimClock` runs activation and motion faster than
  real time.

Defaults when a move gives no speed or force: half the allowed speed (within what the model can do) and
25 % force (capped by the limits), a modest grip for tactile work.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from gripkit.clock import Clock, RealClock
from gripkit.closing import ClosedOnExit
from gripkit.drivers.base import Gripper, GripperLimits, GripperStatus, ObjectState
from gripkit.drivers.robotiq.bus import DEFAULT_BAUD, DEFAULT_FORCE_PCT, DEFAULT_MODEL
from gripkit.drivers.robotiq.calibration import CalibrationStore, calibration_key, default_calibration_path
from gripkit.drivers.robotiq.codec import (
    GOBJ_AT_TARGET,
    GOBJ_CONTACT_CLOSING,
    GOBJ_CONTACT_OPENING,
    GOBJ_MOVING,
    GSTA_ACTIVATING,
    GSTA_ACTIVE,
    Calibration,
    Command,
    ModelProfile,
    Status,
    counts_to_opening_mm,
    decode_status,
    encode_command,
    fault_text,
    force_pct_to_rfr,
    implausible_calibration,
    is_major_fault,
    model_profile,
    position_request,
    speed_mm_s_to_rsp,
    whole_envelope,
)
from gripkit.drivers.robotiq.link import LinkState, ModbusLink
from gripkit.drivers.robotiq.transport import (
    GripperAddress,
    SerialAddress,
    TcpAddress,
    check_slave_id,
    quiet_pymodbus_logging,
)
from gripkit.errors import DeviceError, DeviceTimeout, GripperFault, LimitError, UsageError

__all__ = [
    "Calibration",
    "CalibrationStore",
    "GripperAddress",
    "LinkState",
    "RobotiqGripper",
    "SerialAddress",
    "TcpAddress",
    "calibration_key",
    "default_calibration_path",
    "quiet_pymodbus_logging",
]

log = logging.getLogger(__name__)

POLL_S = 0.005
"""Status polling period while waiting: 200 Hz, the manuals' usual rate (>= 5 ms between commands)."""
END_TOLERANCE_COUNTS = 4
"""How far (position counts, 1.5 mm on a 2F-85) where a motion ended may lie from what its status claims."""

_OBJECT_STATES = {
    GOBJ_MOVING: ObjectState.MOVING,
    GOBJ_CONTACT_OPENING: ObjectState.CONTACT_OPENING,
    GOBJ_CONTACT_CLOSING: ObjectState.CONTACT_CLOSING,
    GOBJ_AT_TARGET: ObjectState.AT_TARGET,
}


class RobotiqGripper(Gripper, ClosedOnExit):
    """A Robotiq 2F gripper, commanded in millimetres of opening; open one with `connect` (or `open_serial`/
    `open_tcp`, which name the address for it)."""

    def __init__(
        self,
        link: ModbusLink,
        *,
        key: str,
        profile: ModelProfile,
        name: str,
        limits: GripperLimits | None,
        calibration: Calibration | None,
        clock: Clock,
        serial: str | None,
    ) -> None:
        self._link = link
        self._where = link.where
        self.profile = profile
        self.min_speed_mm_s = profile.min_speed_mm_s
        self.model = profile.model
        self.name = name
        self.serial = serial
        self.calibration_key = key
        self.calibration = calibration or Calibration.default(profile)
        problem = implausible_calibration(self.calibration, profile)
        if problem is not None:
            raise UsageError(f"gripper {name!r}: calibration refused: {problem}")
        self.limits = limits or whole_envelope(profile)
        self._check_limits_fit_model()
        self.clock = clock
        self.poll_s = POLL_S
        self._command = Command()
        self._last: Status | None = None

    # ------------------------------------------------------------------ opening
    @classmethod
    def connect(
        cls,
        address: GripperAddress,
        *,
        slave_id: int = 9,
        model: str = DEFAULT_MODEL,
        name: str = "gripper",
        limits: GripperLimits | None = None,
        calibration: Calibration | None = None,
        clock: Clock | None = None,
        timeout_s: float = 0.05,
        retries: int = 2,
        serial: str | None = None,
    ) -> RobotiqGripper:
        """Connect at `address` (a serial port or RTU over TCP); reads the status, moves nothing.

        `timeout_s` is the reply timeout (and bounds a TCP connect)."""
        profile = model_profile(model)
        check_slave_id(slave_id)
        quiet_pymodbus_logging()
        where = address.where(name, slave_id)
        client = address.client(name, timeout_s)
        gripper = cls(
            ModbusLink(client, where=where, slave_id=slave_id, retries=retries),
            key=calibration_key(serial, address.address, slave_id),
            profile=profile,
            name=name,
            limits=limits,
            calibration=calibration,
            clock=clock or RealClock(),
            serial=serial,
        )
        if not client.connect():
            raise address.open_error(where, timeout_s)
        gripper._connect(hint=address.silent_hint)
        address.after_connect(client)
        return gripper

    @classmethod
    def open_serial(cls, port: str, *, baud: int = DEFAULT_BAUD, **options: Any) -> RobotiqGripper:
        """`connect` over RS-485 (Robotiq's USB adapter is /dev/ttyUSBn)."""
        return cls.connect(SerialAddress(port, baud), **options)

    @classmethod
    def open_tcp(cls, host: str, port: int, **options: Any) -> RobotiqGripper:
        """`connect` to RTU frames over TCP (a UR tool port's RS-485 URCap on port 54321, or the emulator)."""
        return cls.connect(TcpAddress(host, port), **options)

    def _connect(self, hint: str) -> None:
        """First contact: read the status and seed the command image from it (no reset, no motion)."""
        try:
            status = self._read_status()
        except DeviceTimeout:
            self._link.close()
            if self._link.received():
                raise DeviceTimeout(
                    f"{self._where}: bytes came back but never a valid reply (bad CRC or garbled frames: check "
                    "the RS-485 wiring and termination, the baud rate, and that no other device shares the bus); "
                    "see the device listing", settings=("the device listing",),
                ) from None
            raise DeviceTimeout(f"{self._where}: nothing answered ({hint}); see the device listing",
                                settings=("the device listing",)) from None
        except BaseException:
            self._link.close()
            raise
        self._command = Command(
            rACT=status.gACT,
            rGTO=status.gGTO,
            rPR=status.gPR,
            rSP=speed_mm_s_to_rsp(self.default_speed_mm_s, self.profile),
            rFR=force_pct_to_rfr(self.default_force_pct),
        )

    # ------------------------------------------------------------------ Gripper interface
    @property
    def link_state(self) -> LinkState:
        return self._link.state

    @property
    def default_speed_mm_s(self) -> float:
        """Half the allowed speed, kept inside what the model can do."""
        top = min(self.limits.max_speed_mm_s, self.profile.max_speed_mm_s)
        return max(self.profile.min_speed_mm_s, top / 2)

    @property
    def default_force_pct(self) -> float:
        return min(DEFAULT_FORCE_PCT, self.limits.max_force_pct)

    def status(self) -> GripperStatus:
        return self._to_status(self._read_status())

    def activate(self, timeout_s: float = 5.0, *, reset: bool = False) -> GripperStatus:
        """Make the gripper ready; an active one is left alone. The fingers sweep fully open and closed.

        A latched major fault is refused with `GripperFault` unless `reset=True`, which explicitly recovers
        with the rACT fall/rise handshake (and re-activates even a healthy gripper).
        """
        deadline = self.clock.now() + timeout_s
        raw = self._read_status()
        if is_major_fault(raw.gFLT) and not reset:
            raise GripperFault(
                f"{self._where}: latched fault 0x{raw.gFLT:02X} ({fault_text(raw.gFLT)}); clearing it resets "
                "the gripper and sweeps the fingers: recover by activating it with a reset",
                raw.gFLT, settings=("activating it with a reset",),
            )
        if not reset and raw.gACT and raw.gSTA == GSTA_ACTIVE:
            return self._to_status(raw)
        if reset or not (raw.gACT and raw.gSTA == GSTA_ACTIVATING):
            self._write_read(Command(), "the reset command")
            self._wait_until(
                lambda s: not s.gACT and s.gSTA == 0, deadline, timeout_s, "the reset (gACT 0)", False
            )
            self._write_read(replace(self._command, rACT=1, rGTO=0, rATR=0, rPR=0), "the activation command")
        return self._wait_until(
            lambda s: s.gSTA == GSTA_ACTIVE, deadline, timeout_s, "activation (gSTA 3)", True
        )

    def move(
        self, opening_mm: float, *, speed_mm_s: float | None = None, force_pct: float | None = None
    ) -> GripperStatus:
        """One FC23 exchange: send the target and return the status read with it. Limits are checked first."""
        speed = self.default_speed_mm_s if speed_mm_s is None else float(speed_mm_s)
        force = self.default_force_pct if force_pct is None else float(force_pct)
        self.limits.check(opening_mm, speed, force)
        command = Command(
            rACT=1,
            rGTO=1,
            rPR=self._position_request(opening_mm),
            rSP=speed_mm_s_to_rsp(speed, self.profile),
            rFR=force_pct_to_rfr(force),
        )
        self._require_activated()
        raw = self._write_read(command, "the move command")
        self._raise_on_major_fault(raw, "move")
        return self._to_status(raw)

    def wait_motion(self, timeout_s: float = 5.0) -> GripperStatus:
        """Poll until the motion ends: gPR must echo our rPR before gOBJ is believed, and where the fingers
        ended must agree with it and with the limits (`_check_end`), or it is a `GripperFault`."""
        status = self._wait_motion(timeout_s)
        if self._command.rGTO:
            assert self._last is not None  # the wait has just read it
            self._check_end(self._last)
        return status

    def _check_end(self, raw: Status) -> None:
        """A status that lies about where the fingers are is a fault, not a result: "at target" must be at the
        target, a stop on contact must not be past it, and the fingers must not stand inside `min_opening_mm`
        (a status of 230 counts after asking for 37.8 mm said at_target while the fingers sat 7 mm past the
        sensors' limit)."""
        target = min(max(self._command.rPR, self.calibration.counts_open), self.calibration.counts_closed)
        stroke = self.profile.stroke_mm
        at, asked = (counts_to_opening_mm(c, self.calibration, stroke) for c in (raw.gPO, target))
        slack = END_TOLERANCE_COUNTS
        claim = {
            GOBJ_AT_TARGET: ("at its target", abs(raw.gPO - target) <= slack),
            GOBJ_CONTACT_CLOSING: ("stopped on contact while closing", raw.gPO <= target + slack),
            GOBJ_CONTACT_OPENING: ("stopped on contact while opening", raw.gPO >= target - slack),
        }.get(raw.gOBJ)
        if claim is not None and not claim[1]:
            raise GripperFault(
                f"{self._where}: reports {claim[0]} with the fingers at {raw.gPO} counts ({at:.1f} mm), but was "
                f"asked for {target} counts ({asked:.1f} mm); its status cannot be trusted: check the gripper and "
                "its calibration", raw.gFLT,
            )
        step = stroke / (self.calibration.counts_closed - self.calibration.counts_open)
        if at < self.limits.min_opening_mm - slack * step:
            raise GripperFault(
                f"{self._where}: the fingers stand at {at:.1f} mm ({raw.gPO} counts), inside the "
                f"{self.limits.min_opening_mm:g} mm limit; check the gripper and its calibration", raw.gFLT,
            )

    def _wait_motion(self, timeout_s: float) -> GripperStatus:
        """Poll until the motion ends (gPR echoing our rPR first); no check of where it ended."""
        deadline = self.clock.now() + timeout_s
        target = self._command.rPR

        def ended(raw: Status) -> bool:
            if not raw.gACT or raw.gSTA != GSTA_ACTIVE:
                raise GripperFault(
                    f"{self._where}: the gripper is no longer activated (was it reset?)", raw.gFLT
                )
            if not self._command.rGTO:
                return True  # stopped: nothing to wait for
            return raw.gPR == target and bool(raw.gGTO) and raw.gOBJ != GOBJ_MOVING

        return self._wait_until(ended, deadline, timeout_s, "the motion", True)

    def stop(self) -> GripperStatus:
        """Halt the fingers where they are; in contact, keep squeezing (the command is left as it is)."""
        raw = self._read_status()
        holding = raw.gGTO and raw.gOBJ in (GOBJ_CONTACT_OPENING, GOBJ_CONTACT_CLOSING)
        if holding or not self._command.rGTO:
            return self._to_status(raw)
        return self._to_status(self._write_read(replace(self._command, rGTO=0), "the stop command"))

    def calibrate(self, timeout_s: float = 5.0) -> Calibration:
        """With EMPTY jaws: open fully and read gPO, close fully and read gPO, then open again (top speed,
        minimum force).

        This drives the fingers to both mechanical ends, so it needs limits spanning the whole stroke
        (it refuses otherwise: remove anything, such as tactile sensors, that full closing would crush).
        """
        if self.limits.min_opening_mm > 0 or self.limits.max_opening_mm < self.profile.stroke_mm:
            raise LimitError(
                f"{self._where}: calibration drives the fingers fully open and closed, outside the limits "
                f"{self.limits.min_opening_mm:g}..{self.limits.max_opening_mm:g} mm; calibrate with the full "
                f"0..{self.profile.stroke_mm:g} mm limits and empty jaws"
            )
        self._require_activated()
        speed = speed_mm_s_to_rsp(min(self.limits.max_speed_mm_s, self.profile.max_speed_mm_s), self.profile)
        ends = []
        for position in (0, 255):
            self._write_read(Command(rACT=1, rGTO=1, rPR=position, rSP=speed, rFR=0), "a calibration move")
            self._wait_motion(timeout_s)  # the ends are what it measures: nothing to check them against yet
            raw = self._last
            assert raw is not None  # wait_motion has just read it
            if raw.gOBJ != GOBJ_AT_TARGET:
                raise DeviceError(
                    f"{self._where}: calibration stopped on something at {raw.gPO} counts; empty the jaws"
                )
            ends.append(raw.gPO)
        try:
            calibration = Calibration(ends[0], ends[1])
        except UsageError:
            problem: str | None = f"{ends[0]} counts open and {ends[1]} closed are not a usable range"
        else:
            problem = implausible_calibration(calibration, self.profile)
        if problem is not None:
            raise DeviceError(
                f"{self._where}: calibration read {problem}; nothing stored (is the gripper mechanically "
                f"blocked, or not a {self.model}?)"
            )
        self._write_read(Command(rACT=1, rGTO=1, rPR=0, rSP=speed, rFR=0), "a calibration move")
        self.wait_motion(timeout_s)
        self.calibration = calibration
        return calibration

    def close(self) -> None:
        self._link.close()

    @property
    def where(self) -> str:
        return self._where

    @property
    def opening_step_mm(self) -> float:  # type: ignore[override]
        """One position count of this gripper's calibration, in mm of opening."""
        return self.profile.stroke_mm / (self.calibration.counts_closed - self.calibration.counts_open)

    def nearest_opening_mm(self, opening_mm: float) -> float:
        """The opening of the count `move(opening_mm)` requests (inside the limits)."""
        counts = self._position_request(opening_mm)
        return counts_to_opening_mm(counts, self.calibration, self.profile.stroke_mm)

    def describe(self) -> dict[str, Any]:
        data = super().describe()
        data["connection"] = self._where
        data["calibration"] = {
            "counts_open": self.calibration.counts_open,
            "counts_closed": self.calibration.counts_closed,
        }
        return data

    # ------------------------------------------------------------------ internals
    def _check_limits_fit_model(self) -> None:
        if self.limits.max_opening_mm > self.profile.stroke_mm:
            raise LimitError(
                f"gripper {self.name!r}: max opening {self.limits.max_opening_mm:g} mm exceeds the "
                f"{self.model} stroke of {self.profile.stroke_mm:g} mm"
            )
        if self.limits.max_speed_mm_s < self.profile.min_speed_mm_s:
            raise LimitError(
                f"gripper {self.name!r}: the limits allow at most {self.limits.max_speed_mm_s:g} mm/s, but a "
                f"{self.model} cannot move slower than {self.profile.min_speed_mm_s:g} mm/s"
            )

    def _position_request(self, opening_mm: float) -> int:
        counts = position_request(opening_mm, self.calibration, self.profile.stroke_mm, self.limits)
        if counts is None:
            low, high = self.limits.min_opening_mm, self.limits.max_opening_mm
            step = self.profile.stroke_mm / (self.calibration.counts_closed - self.calibration.counts_open)
            raise LimitError(
                f"{self._where}: no position count lies inside the limits {low:g}..{high:g} mm (one count is "
                f"{step:.2f} mm of opening); widen them"
            )
        return counts

    def _require_activated(self) -> None:
        raw = self._last
        if raw is None or not raw.gACT or raw.gSTA != GSTA_ACTIVE:
            raise GripperFault(
                f"{self._where}: the gripper is not activated; activate it first", 0x07, settings=("activate it",)
            )

    def _raise_on_major_fault(self, raw: Status, action: str) -> None:
        if is_major_fault(raw.gFLT):
            raise GripperFault(
                f"{self._where}: {action} stopped by fault 0x{raw.gFLT:02X} ({fault_text(raw.gFLT)}); "
                "recover by activating it with a reset",
                raw.gFLT, settings=("activating it with a reset",),
            )

    def _wait_until(
        self, done: Callable[[Status], bool], deadline: float, timeout_s: float, what: str, check_faults: bool
    ) -> GripperStatus:
        while True:
            raw = self._read_status()
            if check_faults:
                self._raise_on_major_fault(raw, what)
            if done(raw):
                return self._to_status(raw)
            if self.clock.now() >= deadline:
                status = self._to_status(raw)
                raise DeviceTimeout(
                    f"{self._where}: {what} did not finish within {timeout_s:g} s (fingers at "
                    f"{status.opening_mm:.1f} mm, {status.object.value}, fault 0x{raw.gFLT:02X})"
                )
            self.clock.sleep(self.poll_s)

    def _read_status(self) -> Status:
        return self._remember(self._link.read_status())

    def _write_read(self, command: Command, what: str) -> Status:
        self._command = command
        return self._remember(self._link.write_read(encode_command(command), what))

    def _remember(self, registers: list[int]) -> Status:
        self._last = decode_status(registers)
        return self._last

    def _to_status(self, raw: Status) -> GripperStatus:
        stroke = self.profile.stroke_mm
        return GripperStatus(
            timestamp_s=self.clock.now(),
            activated=bool(raw.gACT) and raw.gSTA == GSTA_ACTIVE,
            activating=bool(raw.gACT) and raw.gSTA == GSTA_ACTIVATING,
            going=bool(raw.gGTO),
            object=_OBJECT_STATES[raw.gOBJ],
            opening_mm=counts_to_opening_mm(raw.gPO, self.calibration, stroke),
            requested_opening_mm=counts_to_opening_mm(raw.gPR, self.calibration, stroke),
            position_counts=raw.gPO,
            requested_counts=raw.gPR,
            fault=raw.gFLT,
            fault_text=fault_text(raw.gFLT),
            fault_major=is_major_fault(raw.gFLT),
            current_ma=raw.current_ma,
        )
