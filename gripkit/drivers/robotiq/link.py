"""The Modbus exchanges with one Robotiq: bounded attempts, one request on the wire at a time, the link state.

Only a well-formed reply of the right kind counts. Three failed exchanges in a row mark the link faulted and
close the transport, so the next exchange reopens it; one good exchange makes it operational again. Failures
are said as what happened (no reply, garbled replies), not as a link state.
"""

from __future__ import annotations

import select
import socket
import threading
from collections import Counter
from collections.abc import Callable
from enum import StrEnum
from typing import Any

from pymodbus.exceptions import ModbusException

from gripkit.drivers.robotiq.codec import (
    COMMAND_ADDRESS,
    FC_READ_INPUT,
    FC_READ_WRITE,
    STATUS_ADDRESS,
    STATUS_REGISTERS,
)
from gripkit.errors import DeviceTimeout, one_line

FAILED_EXCHANGES_TO_FAULT = 3

_SILENT = "no reply"
_GARBLED = "garbled reply (bytes, but no valid frame)"


class LinkState(StrEnum):
    """Whether the last exchanges with the gripper succeeded."""

    OPERATIONAL = "operational"
    FAULTED = "faulted"


class ModbusLink:
    """Status reads and command writes to one slave over one pymodbus client; `where` names it in errors."""

    def __init__(self, client: Any, *, where: str, slave_id: int, retries: int) -> None:
        self.client = client
        self.where = where
        self.slave_id = slave_id
        self.retries = max(0, int(retries))
        self.state = LinkState.OPERATIONAL
        self.answered = False
        """Whether the gripper has answered at least once (a silence then means it stopped answering)."""
        self._failures = 0
        self._lock = threading.Lock()  # one request on the wire at a time, whichever thread asks

    def read_status(self, what: str = "a status read") -> list[int]:
        """The status registers (FC04)."""
        return self._exchange(
            what,
            lambda: self.client.read_input_registers(STATUS_ADDRESS, count=STATUS_REGISTERS, device_id=self.slave_id),
            FC_READ_INPUT,
        )

    def write_read(self, values: list[int], what: str) -> list[int]:
        """Write the command registers and read the status in the same exchange (FC23)."""
        return self._exchange(
            what,
            lambda: self.client.readwrite_registers(
                read_address=STATUS_ADDRESS,
                read_count=STATUS_REGISTERS,
                write_address=COMMAND_ADDRESS,
                values=values,
                device_id=self.slave_id,
            ),
            FC_READ_WRITE,
        )

    def received(self) -> int:
        """Bytes received so far, framed or not."""
        return int(getattr(self.client, "bytes_received", 0))

    def close(self) -> None:
        self.client.close()

    def _exchange(self, what: str, call: Callable[[], Any], function_code: int) -> list[int]:
        with self._lock:
            return self._exchange_locked(what, call, function_code)

    def _exchange_locked(self, what: str, call: Callable[[], Any], function_code: int) -> list[int]:
        problems: list[str] = []
        for _ in range(self.retries + 1):
            self._drain_stale_input()
            before = self.received()
            try:
                reply = call()
            except (ModbusException, OSError) as exc:
                if "No response" not in str(exc):
                    problems.append(f"connection problem: {one_line(exc)}")
                else:
                    problems.append(_GARBLED if self.received() > before else _SILENT)
                continue
            if reply.isError():
                problems.append(f"exception reply {reply}")
            elif reply.function_code != function_code or len(reply.registers) < STATUS_REGISTERS:
                problems.append("a reply that does not match the request")
            else:
                self._failures = 0
                self.state = LinkState.OPERATIONAL
                self.answered = True
                return list(reply.registers[:STATUS_REGISTERS])
        self._failures += 1
        if self._failures >= FAILED_EXCHANGES_TO_FAULT and self.state is LinkState.OPERATIONAL:
            self.state = LinkState.FAULTED
            self.client.close()  # the next exchange reconnects from scratch
        raise DeviceTimeout(f"{self.where}: {self._failure_line(what, problems)}")

    def _failure_line(self, what: str, problems: list[str]) -> str:
        """What went wrong in the attempts of one exchange, said as what happened (not as a link state)."""
        attempts = len(problems)
        tally = ", ".join(f"{n}× {p}" for p, n in Counter(problems).items()) if len(set(problems)) > 1 else ""
        failed = f"{what} failed after {attempts} attempt{'s' if attempts > 1 else ''}"
        if set(problems) == {_SILENT}:
            said = (
                f"{failed}: the gripper stopped answering (no reply to any; it had answered before: check its "
                "power, cable and adapter)" if self.answered else f"{failed}: no reply"
            )
        elif _GARBLED in problems:
            said = (
                f"{failed}: replies came back garbled (bad CRC, or not a frame for slave id {self.slave_id}: "
                "check the RS-485 wiring and termination and the baud rate)"
            )
        else:
            said = f"{failed}: {problems[-1]}"
        if tally:
            said += f" [{tally}]"
        if self.state is LinkState.FAULTED:
            said += f"; {self._failures} exchanges in a row failed: the link is reopened on the next request"
        return said

    def _drain_stale_input(self) -> None:
        """Throw away late replies to earlier attempts (RTU has no transaction id to tell them apart).

        The serial client flushes its input itself before sending; a TCP socket needs it done here.
        """
        sock = getattr(self.client, "socket", None)
        if not isinstance(sock, socket.socket):
            return
        try:
            while select.select([sock], [], [], 0)[0]:
                if not sock.recv(4096):
                    self.client.close()  # peer closed: reconnect on the next attempt
                    return
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.client.close()
