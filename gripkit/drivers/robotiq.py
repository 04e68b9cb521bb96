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
  (`link_state`), and the next exchange reopens the transport. One good exchange makes it operational again.
- All waiting goes through the injected clock, so a `SimClock` runs activation and motion faster than
  real time.

Defaults when a move gives no speed or force: half the allowed speed (within what the model can do) and
25 % force (capped by the limits), a modest grip for tactile work.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import select
import socket
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException
from pymodbus.framer import FramerType

from ..clock import Clock, RealClock
from ..errors import (
    ConfigError,
    DeviceError,
    DeviceNotFound,
    DeviceTimeout,
    GripperFault,
    LimitError,
    UsageError,
    one_line,
)
from .base import Gripper, GripperLimits, GripperStatus, ObjectState
from .robotiq_codec import (
    COMMAND_ADDRESS,
    FC_READ_INPUT,
    FC_READ_WRITE,
    GOBJ_AT_TARGET,
    GOBJ_CONTACT_CLOSING,
    GOBJ_CONTACT_OPENING,
    GOBJ_MOVING,
    GSTA_ACTIVATING,
    GSTA_ACTIVE,
    STATUS_ADDRESS,
    STATUS_REGISTERS,
    Calibration,
    Command,
    ModelProfile,
    Status,
    counts_to_opening_mm,
    decode_status,
    encode_command,
    fault_text,
    force_pct_to_rfr,
    is_major_fault,
    model_profile,
    opening_mm_to_counts,
    speed_mm_s_to_rsp,
)
from .serial_ports import ensure_low_latency

__all__ = [
    "Calibration",
    "CalibrationStore",
    "LinkState",
    "RobotiqGripper",
    "calibration_key",
    "default_calibration_path",
    "quiet_pymodbus_logging",
]

log = logging.getLogger(__name__)

FAILED_EXCHANGES_TO_FAULT = 3
DEFAULT_FORCE_PCT = 25.0
POLL_S = 0.005
"""Status polling period while waiting: 200 Hz, the manuals' usual rate (>= 5 ms between commands)."""

_OBJECT_STATES = {
    GOBJ_MOVING: ObjectState.MOVING,
    GOBJ_CONTACT_OPENING: ObjectState.CONTACT_OPENING,
    GOBJ_CONTACT_CLOSING: ObjectState.CONTACT_CLOSING,
    GOBJ_AT_TARGET: ObjectState.AT_TARGET,
}


def quiet_pymodbus_logging() -> None:
    """Silence pymodbus's own error logging (we report failures ourselves), unless someone configured it."""
    logger = logging.getLogger("pymodbus")
    if logger.level == logging.NOTSET:
        logger.setLevel(logging.CRITICAL)


_SILENT = "no reply"
_GARBLED = "garbled reply (bytes, but no valid frame)"


class LinkState(StrEnum):
    """Whether the last exchanges with the gripper succeeded."""

    OPERATIONAL = "operational"
    FAULTED = "faulted"


class RobotiqGripper(Gripper):
    """A Robotiq 2F gripper, commanded in millimetres of opening; open one with `open_serial`/`open_tcp`."""

    def __init__(
        self,
        client: Any,
        *,
        where: str,
        key: str,
        slave_id: int,
        profile: ModelProfile,
        name: str,
        limits: GripperLimits | None,
        calibration: Calibration | None,
        clock: Clock,
        retries: int,
        serial: str | None,
    ) -> None:
        self._client = client
        self._where = where
        self._slave_id = slave_id
        self.profile = profile
        self.min_speed_mm_s = profile.min_speed_mm_s
        self.model = profile.model
        self.name = name
        self.serial = serial
        self.calibration_key = key
        self.calibration = calibration or Calibration.default(profile)
        self.limits = limits or GripperLimits(0.0, profile.stroke_mm, profile.max_speed_mm_s, 100.0)
        self._check_limits_fit_model()
        self.clock = clock
        self.retries = max(0, int(retries))
        self.poll_s = POLL_S
        self._failures = 0
        self._exchange_lock = threading.Lock()  # one request on the wire at a time, whichever thread asks
        self._link = LinkState.OPERATIONAL
        self._command = Command()
        self._last: Status | None = None

    # ------------------------------------------------------------------ opening
    @classmethod
    def open_serial(
        cls,
        port: str,
        *,
        slave_id: int = 9,
        baud: int = 115200,
        model: str = "2F-85",
        name: str = "gripper",
        limits: GripperLimits | None = None,
        calibration: Calibration | None = None,
        clock: Clock | None = None,
        timeout_s: float = 0.05,
        retries: int = 2,
        serial: str | None = None,
    ) -> RobotiqGripper:
        """Connect over RS-485 (Robotiq's USB adapter is /dev/ttyUSBn); reads the status, moves nothing."""
        profile = model_profile(model)
        _check_slave_id(slave_id)
        quiet_pymodbus_logging()
        where = f"gripper {name!r} on {port} ({baud} baud, slave id {slave_id})"
        client = _PromptSerialClient(
            port,
            framer=FramerType.RTU,
            baudrate=baud,
            timeout=timeout_s,
            retries=0,
            reconnect_delay=0,
            name=name,
        )
        gripper = cls(
            client,
            where=where,
            key=calibration_key(serial, port, slave_id),
            slave_id=slave_id,
            profile=profile,
            name=name,
            limits=limits,
            calibration=calibration,
            clock=clock or RealClock(),
            retries=retries,
            serial=serial,
        )
        if not client.connect():
            raise _serial_open_error(port, where)
        gripper._connect(hint="wrong slave id or baud rate, or no powered gripper on this port")
        warning = ensure_low_latency(port, client.socket)
        if warning:
            log.warning(warning)
        return gripper

    @classmethod
    def open_tcp(
        cls,
        host: str,
        port: int,
        *,
        slave_id: int = 9,
        model: str = "2F-85",
        name: str = "gripper",
        limits: GripperLimits | None = None,
        calibration: Calibration | None = None,
        clock: Clock | None = None,
        timeout_s: float = 0.05,
        retries: int = 2,
        serial: str | None = None,
    ) -> RobotiqGripper:
        """Connect to RTU frames over TCP (a UR tool port's RS-485 URCap on port 54321, or the emulator).

        `timeout_s` also bounds the TCP connect.
        """
        profile = model_profile(model)
        _check_slave_id(slave_id)
        quiet_pymodbus_logging()
        where = f"gripper {name!r} at tcp {host}:{port} (RTU framing, slave id {slave_id})"
        client = _NoDelayTcpClient(
            host, port=port, framer=FramerType.RTU, timeout=timeout_s, retries=0, reconnect_delay=0, name=name
        )
        gripper = cls(
            client,
            where=where,
            key=calibration_key(serial, f"{host}:{port}", slave_id),
            slave_id=slave_id,
            profile=profile,
            name=name,
            limits=limits,
            calibration=calibration,
            clock=clock or RealClock(),
            retries=retries,
            serial=serial,
        )
        if not client.connect():
            raise _tcp_connect_error(host, port, timeout_s, where)
        gripper._connect(hint="wrong slave id, or no powered gripper behind this port")
        return gripper

    def _connect(self, hint: str) -> None:
        """First contact: read the status and seed the command image from it (no reset, no motion)."""
        try:
            status = self._read_status()
        except DeviceTimeout:
            self._client.close()
            if self._received():
                raise DeviceTimeout(
                    f"{self._where}: bytes came back but never a valid reply (bad CRC or garbled frames: check "
                    "the RS-485 wiring and termination, the baud rate, and that no other device shares the bus); "
                    "run `gripkit devices`"
                ) from None
            raise DeviceTimeout(f"{self._where}: nothing answered ({hint}); run `gripkit devices`") from None
        except BaseException:
            self._client.close()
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
        return self._link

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
                f"the gripper and sweeps the fingers: run `gripkit gripper activate --reset`",
                raw.gFLT,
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
        """Poll until the motion ends: gPR must echo our rPR before gOBJ is believed."""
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
            self.wait_motion(timeout_s)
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
            raise DeviceError(
                f"{self._where}: calibration read {ends[0]} counts open and {ends[1]} closed, which is not a "
                f"usable range; is the gripper mechanically blocked?"
            ) from None
        self._write_read(Command(rACT=1, rGTO=1, rPR=0, rSP=speed, rFR=0), "a calibration move")
        self.wait_motion(timeout_s)
        self.calibration = calibration
        return calibration

    def close(self) -> None:
        self._client.close()

    def describe(self) -> dict[str, Any]:
        data = super().describe()
        data["connection"] = self._where
        data["calibration"] = {
            "counts_open": self.calibration.counts_open,
            "counts_closed": self.calibration.counts_closed,
        }
        return data

    def __enter__(self) -> RobotiqGripper:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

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
        """The count nearest to `opening_mm` whose opening still lies inside the limits."""
        counts = opening_mm_to_counts(opening_mm, self.calibration, self.profile.stroke_mm)

        def opening(c: int) -> float:
            return counts_to_opening_mm(c, self.calibration, self.profile.stroke_mm)

        while counts > 0 and opening(counts) < self.limits.min_opening_mm:
            counts -= 1
        while counts < 255 and opening(counts) > self.limits.max_opening_mm:
            counts += 1
        counts = max(0, min(255, counts))
        low, high = self.limits.min_opening_mm, self.limits.max_opening_mm
        if not low <= opening(counts) <= high:  # limits narrower than one count: no count lies inside them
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
                f"{self._where}: the gripper is not activated; run `gripkit gripper activate` first", 0x07
            )

    def _raise_on_major_fault(self, raw: Status, action: str) -> None:
        if is_major_fault(raw.gFLT):
            raise GripperFault(
                f"{self._where}: {action} stopped by fault 0x{raw.gFLT:02X} ({fault_text(raw.gFLT)}); "
                f"recover with `gripkit gripper activate --reset`",
                raw.gFLT,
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
        registers = self._exchange(
            "a status read",
            lambda: self._client.read_input_registers(
                STATUS_ADDRESS, count=STATUS_REGISTERS, device_id=self._slave_id
            ),
            FC_READ_INPUT,
        )
        return self._remember(registers)

    def _write_read(self, command: Command, what: str) -> Status:
        self._command = command
        values = encode_command(command)
        registers = self._exchange(
            what,
            lambda: self._client.readwrite_registers(
                read_address=STATUS_ADDRESS,
                read_count=STATUS_REGISTERS,
                write_address=COMMAND_ADDRESS,
                values=values,
                device_id=self._slave_id,
            ),
            FC_READ_WRITE,
        )
        return self._remember(registers)

    def _remember(self, registers: list[int]) -> Status:
        self._last = decode_status(registers)
        return self._last

    def _exchange(self, what: str, call: Callable[[], Any], function_code: int) -> list[int]:
        """One request with bounded attempts; only a well-formed reply of the right kind counts."""
        with self._exchange_lock:
            return self._exchange_locked(what, call, function_code)

    def _exchange_locked(self, what: str, call: Callable[[], Any], function_code: int) -> list[int]:
        problems: list[str] = []
        for _ in range(self.retries + 1):
            self._drain_stale_input()
            before = self._received()
            try:
                reply = call()
            except (ModbusException, OSError) as exc:
                if "No response" not in str(exc):
                    problems.append(f"connection problem: {one_line(exc)}")
                else:
                    problems.append(_GARBLED if self._received() > before else _SILENT)
                continue
            if reply.isError():
                problems.append(f"exception reply {reply}")
            elif reply.function_code != function_code or len(reply.registers) < STATUS_REGISTERS:
                problems.append("a reply that does not match the request")
            else:
                self._failures = 0
                self._link = LinkState.OPERATIONAL
                return list(reply.registers[:STATUS_REGISTERS])
        self._failures += 1
        if self._failures >= FAILED_EXCHANGES_TO_FAULT and self._link is LinkState.OPERATIONAL:
            self._link = LinkState.FAULTED
            self._client.close()  # the next exchange reconnects from scratch
        raise DeviceTimeout(f"{self._where}: {self._failure_line(what, problems)}")

    def _received(self) -> int:
        return int(getattr(self._client, "bytes_received", 0))

    def _failure_line(self, what: str, problems: list[str]) -> str:
        """What went wrong in the attempts of one exchange, said as what happened (not as a link state)."""
        attempts = len(problems)
        tally = ", ".join(f"{n}× {p}" for p, n in Counter(problems).items()) if len(set(problems)) > 1 else ""
        failed = f"{what} failed after {attempts} attempt{'s' if attempts > 1 else ''}"
        if set(problems) == {_SILENT}:
            said = (
                f"{failed}: the gripper stopped answering (no reply to any; it had answered before: check its "
                "power, cable and adapter)" if self._last is not None else f"{failed}: no reply"
            )
        elif _GARBLED in problems:
            said = (
                f"{failed}: replies came back garbled (bad CRC, or not a frame for slave id {self._slave_id}: "
                "check the RS-485 wiring and termination and the baud rate)"
            )
        else:
            said = f"{failed}: {problems[-1]}"
        if tally:
            said += f" [{tally}]"
        if self._link is LinkState.FAULTED:
            said += f"; {self._failures} exchanges in a row failed: the link is reopened on the next request"
        return said

    def _drain_stale_input(self) -> None:
        """Throw away late replies to earlier attempts (RTU has no transaction id to tell them apart).

        The serial client flushes its input itself before sending; a TCP socket needs it done here.
        """
        sock = getattr(self._client, "socket", None)
        if not isinstance(sock, socket.socket):
            return
        try:
            while select.select([sock], [], [], 0)[0]:
                if not sock.recv(4096):
                    self._client.close()  # peer closed: reconnect on the next attempt
                    return
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._client.close()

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


class _PromptSerialClient(ModbusSerialClient):
    """pymodbus's serial client, except that a read returns as soon as bytes have arrived.

    The stock client sleeps in 1 ms steps until the input stops growing, which costs about 2 ms on every
    exchange; the RTU framer already asks for more until a frame is complete, so waiting for readability
    is enough (0.4 ms instead of 2.5 ms per FC23 over a pty).
    """

    bytes_received = 0
    """Every byte read, framed or not: tells a garbled reply (bad CRC) from none at all."""

    def recv(self, size: int | None) -> bytes:
        data = self._recv(size)
        self.bytes_received += len(data)
        return data

    def _recv(self, size: int | None) -> bytes:
        port = self.socket
        if size is not None or port is None or not hasattr(port, "fileno"):
            return super().recv(size)
        try:
            if not select.select([port.fileno()], [], [], self.comm_params.timeout_connect)[0]:
                return b""
            return port.read(port.in_waiting or 1)
        except OSError:
            self.close()
            raise ConnectionException(str(self)) from None


class _NoDelayTcpClient(ModbusTcpClient):
    """pymodbus's TCP client with Nagle's algorithm off on every socket it opens (it reopens after failures).

    A request is one small write. After a reply is lost, the peer delays its ACK of the unanswered request
    (delayed ACK, up to 40 ms on Linux), and Nagle holds the retry until that ACK comes: the retry reached the
    gripper after the reply timeout and the exchange failed, although one attempt in three had been lost.
    """

    bytes_received = 0
    """Every byte read, framed or not: tells a garbled reply (bad CRC) from none at all."""

    def recv(self, size: int | None) -> bytes:
        data = super().recv(size)
        self.bytes_received += len(data)
        return data

    def connect(self) -> bool:
        connected = super().connect()
        if connected and self.socket is not None:
            try:
                self.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass  # not a TCP socket after all: nothing to switch off
        return connected


# ---------------------------------------------------------------------------------- connect errors
def _check_slave_id(slave_id: int) -> None:
    if not 1 <= slave_id <= 247:
        raise UsageError(f"Modbus slave id {slave_id} is outside 1..247 (the Robotiq default is 9)")


def _serial_open_error(port: str, where: str) -> DeviceError:
    """Why pymodbus could not open a serial port, as one line with the fix."""
    import serial

    if "://" not in port and not os.path.exists(port):
        return DeviceNotFound(
            f"{where}: no such serial port; plug in the adapter or pick a port from `gripkit devices`"
        )
    try:
        serial.serial_for_url(port, baudrate=115200, exclusive=True).close()
    except (serial.SerialException, OSError) as exc:
        code = getattr(exc, "errno", None)
        if code in (errno.EACCES, errno.EPERM):
            return DeviceError(
                f"{where}: permission denied; add yourself to the dialout group "
                f"(sudo usermod -aG dialout $USER, then log out and in)"
            )
        if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "lock" in str(exc).lower():
            return DeviceError(
                f"{where}: the port is busy; another program holds it (find it with `fuser {port}`)"
            )
        if code == errno.ENOENT:
            return DeviceNotFound(f"{where}: no such serial port; pick a port from `gripkit devices`")
        return DeviceError(f"{where}: cannot open the port ({exc})")
    return DeviceError(f"{where}: the port could not be opened (it opened on a second try: flaky adapter?)")


def _tcp_connect_error(host: str, port: int, timeout_s: float, where: str) -> DeviceError:
    try:
        socket.create_connection((host, port), timeout=max(timeout_s, 0.5)).close()
    except ConnectionRefusedError:
        return DeviceNotFound(f"{where}: connection refused; is the emulator or the tool-port URCap running?")
    except socket.gaierror as exc:
        return DeviceNotFound(f"{where}: unknown host ({exc.strerror})")
    except OSError as exc:
        return DeviceError(f"{where}: cannot connect ({exc.strerror or exc})")
    return DeviceError(f"{where}: cannot connect within {timeout_s:g} s (slow network? raise timeout_s)")


# ------------------------------------------------------------------------------ calibration store
def default_calibration_path() -> Path:
    """$GRIPKIT_CALIBRATION, or ~/.config/gripkit/calibration.json."""
    override = os.environ.get("GRIPKIT_CALIBRATION")
    return Path(override) if override else Path.home() / ".config" / "gripkit" / "calibration.json"


def calibration_key(serial: str | None, port: str, slave_id: int) -> str:
    """Grippers are stored by serial number, or by "port:slave id" when the serial is not known."""
    return serial if serial else f"{port}:{slave_id}"


class CalibrationStore:
    """A small JSON file of per-gripper calibrations: {"version": 1, "grippers": {key: {...}}}."""

    VERSION = 1

    def __init__(self, path: Path | str | None = None) -> None:
        self.path = Path(path) if path is not None else default_calibration_path()

    def load(self, key: str, *, model: str | None = None) -> Calibration | None:
        """The stored calibration for `key`, None when there is none.

        With `model`, an entry recorded for another model is refused: its counts belong to other fingers.
        """
        entry = self._read().get(key)
        if entry is None:
            return None
        try:
            calibration = Calibration(int(entry["counts_open"]), int(entry["counts_closed"]))
        except (KeyError, TypeError, ValueError, UsageError) as exc:
            raise ConfigError(f"calibration file {self.path}: entry {key!r} is malformed ({exc})") from None
        recorded = entry.get("model")
        if model is not None and recorded is not None and str(recorded).upper() != model.upper():
            raise ConfigError(
                f"calibration file {self.path}: entry {key!r} was measured on a {recorded}, this gripper is a "
                f"{model}; calibrate it again (`gripkit gripper calibrate`)"
            )
        return calibration

    def save(self, key: str, calibration: Calibration, model: str | None = None) -> None:
        """Store (or replace) one gripper's calibration; the file is replaced atomically."""
        grippers = self._read()
        grippers[key] = {"counts_open": calibration.counts_open, "counts_closed": calibration.counts_closed}
        if model:
            grippers[key]["model"] = model
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_name(self.path.name + ".tmp")
        temporary.write_text(json.dumps({"version": self.VERSION, "grippers": grippers}, indent=2) + "\n")
        os.replace(temporary, self.path)

    def _read(self) -> dict[str, Any]:
        try:
            data = json.loads(self.path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"calibration file {self.path} cannot be read ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("grippers"), dict):
            raise ConfigError(f"calibration file {self.path} is not a gripkit calibration file")
        return data["grippers"]
