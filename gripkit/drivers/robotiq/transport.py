"""Where a Robotiq is reached: an RS-485 port or RTU frames over TCP, and why opening one failed.

The two addresses differ only in how the pymodbus client is made, how the address reads in a message and
what is checked after connecting; `RobotiqGripper.connect` opens either the same way.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket
from dataclasses import dataclass
from typing import Any

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException
from pymodbus.framer import FramerType

from gripkit.drivers.robotiq.bus import DEFAULT_BAUD, DEFAULT_SLAVE_ID, SLAVE_ID_HIGH, SLAVE_ID_LOW
from gripkit.drivers.serial_ports import ensure_low_latency
from gripkit.errors import DeviceError, DeviceNotFound, UsageError

log = logging.getLogger(__name__)


def quiet_pymodbus_logging() -> None:
    """Silence pymodbus's own error logging (we report failures ourselves), unless someone configured it."""
    logger = logging.getLogger("pymodbus")
    if logger.level == logging.NOTSET:
        logger.setLevel(logging.CRITICAL)


def check_slave_id(slave_id: int) -> None:
    if not SLAVE_ID_LOW <= slave_id <= SLAVE_ID_HIGH:
        raise UsageError(f"Modbus slave id {slave_id} is outside {SLAVE_ID_LOW}..{SLAVE_ID_HIGH} (the Robotiq default "
                         f"is {DEFAULT_SLAVE_ID})")


@dataclass(frozen=True)
class SerialAddress:
    """An RS-485 adapter (Robotiq's USB adapter is /dev/ttyUSBn)."""

    port: str
    baud: int = DEFAULT_BAUD

    silent_hint = "wrong slave id or baud rate, or no powered gripper on this port"

    @property
    def address(self) -> str:
        """The address as calibrations are keyed by it."""
        return self.port

    def where(self, name: str, slave_id: int) -> str:
        return f"gripper {name!r} on {self.port} ({self.baud} baud, slave id {slave_id})"

    def client(self, name: str, timeout_s: float) -> Any:
        return _PromptSerialClient(self.port, baudrate=self.baud, **_client_settings(name, timeout_s))

    def open_error(self, where: str, timeout_s: float) -> DeviceError:
        """Why pymodbus could not open the port, as one line with the fix."""
        import serial

        port = self.port
        if "://" not in port and not os.path.exists(port):
            return DeviceNotFound(
                f"{where}: no such serial port; plug in the adapter or pick a port from the device listing",
                settings=("the device listing",),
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
                return DeviceNotFound(f"{where}: no such serial port; pick a port from the device listing",
                                      settings=("the device listing",))
            return DeviceError(f"{where}: cannot open the port ({exc})")
        return DeviceError(f"{where}: the port could not be opened (it opened on a second try: flaky adapter?)")

    def after_connect(self, client: Any) -> None:
        """A USB serial adapter's default 16 ms latency timer would dominate every exchange: warn about it."""
        warning = ensure_low_latency(self.port, client.socket)
        if warning:
            log.warning(warning)


@dataclass(frozen=True)
class TcpAddress:
    """RTU frames over TCP: a UR tool port's RS-485 URCap (port 54321), or the emulator."""

    host: str
    port: int

    silent_hint = "wrong slave id, or no powered gripper behind this port"

    @property
    def address(self) -> str:
        """The address as calibrations are keyed by it."""
        return f"{self.host}:{self.port}"

    def where(self, name: str, slave_id: int) -> str:
        return f"gripper {name!r} at tcp {self.host}:{self.port} (RTU framing, slave id {slave_id})"

    def client(self, name: str, timeout_s: float) -> Any:
        """`timeout_s` also bounds the TCP connect."""
        return _NoDelayTcpClient(self.host, port=self.port, **_client_settings(name, timeout_s))

    def open_error(self, where: str, timeout_s: float) -> DeviceError:
        try:
            socket.create_connection((self.host, self.port), timeout=max(timeout_s, 0.5)).close()
        except ConnectionRefusedError:
            return DeviceNotFound(f"{where}: connection refused; is the emulator or the tool-port URCap running?")
        except socket.gaierror as exc:
            return DeviceNotFound(f"{where}: unknown host ({exc.strerror})")
        except OSError as exc:
            return DeviceError(f"{where}: cannot connect ({exc.strerror or exc})")
        return DeviceError(f"{where}: cannot connect within {timeout_s:g} s (slow network? raise timeout_s)")

    def after_connect(self, client: Any) -> None:
        """Nothing to check on a TCP link."""


GripperAddress = SerialAddress | TcpAddress


def _client_settings(name: str, timeout_s: float) -> dict[str, Any]:
    """What either client is opened with: RTU frames, one try per exchange (the link does the retrying,
    `ModbusLink.retries`), no reconnect delay."""
    return {"framer": FramerType.RTU, "timeout": timeout_s, "retries": 0, "reconnect_delay": 0, "name": name}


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
