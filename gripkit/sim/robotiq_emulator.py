"""The emulated gripper's Modbus-RTU slave: a `GripperModel` behind pymodbus's current server API.

The driver cannot tell it from a real 2F: the same registers at 1000/2000, RTU framing, FC03/FC04/FC16/FC23,
and silence (no exception replies) on requests for another slave id, bad CRCs or anything it refuses.
It serves over a pseudo-terminal (`serve_pty`, the path pyserial opens like /dev/ttyUSB0) or TCP with RTU
framing (`serve_tcp`, like a UR tool port). Its asyncio loop runs in a background thread, one per emulator,
so several emulators (the two grippers of a rig) can run in one process.

Fault injection for tests: drop, corrupt, delay or misaddress replies, lose requests, go silent, and raise a
gFLT fault in the model.
"""

from __future__ import annotations

import asyncio
import fcntl
import os
import socket
import threading
import tty
from collections.abc import Coroutine
from types import TracebackType
from typing import Any

from gripkit.drivers.robotiq.bus import DEFAULT_SLAVE_ID, SLAVE_ID_HIGH, SLAVE_ID_LOW
from gripkit.drivers.robotiq.codec import (
    COMMAND_ADDRESS,
    FC_READ_WRITE,
    STATUS_ADDRESS,
    STATUS_REGISTERS,
    append_crc,
    encode_command,
)
from gripkit.drivers.robotiq.transport import quiet_pymodbus_logging
from gripkit.errors import DeviceError
from gripkit.sim.gripper_model import GripperModel

_BLOCK_REGISTERS = 8
_PTY_BAUD = 115200
_CALL_TIMEOUT_S = 5.0


class RobotiqEmulator:
    """A Robotiq 2F Modbus-RTU slave answering for one `GripperModel` on one slave id."""

    def __init__(self, model: GripperModel, *, slave_id: int = DEFAULT_SLAVE_ID) -> None:
        if not SLAVE_ID_LOW <= slave_id <= SLAVE_ID_HIGH:
            raise ValueError(f"Modbus slave ids are {SLAVE_ID_LOW}..{SLAVE_ID_HIGH}, got {slave_id}")
        self.model = model
        self.slave_id = slave_id
        self._lock = threading.Lock()
        self._drop = 0
        self._corrupt = 0
        self._misaddress = 0
        self._lose = 0
        self._delay_s = 0.0
        self._silent = False
        self._requests = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._servers: list[Any] = []
        self._fds: list[int] = []
        self._relay_fds: list[int] = []

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> RobotiqEmulator:
        """Start the background loop (idempotent); `serve_pty`/`serve_tcp` call it as needed."""
        if self._thread is not None:
            return self
        quiet_pymodbus_logging()
        loop = asyncio.new_event_loop()
        ready = threading.Event()

        def run() -> None:
            asyncio.set_event_loop(loop)
            loop.call_soon(ready.set)
            loop.run_forever()

        self._loop = loop
        self._thread = threading.Thread(target=run, name=f"robotiq-emulator-{self.slave_id}", daemon=True)
        self._thread.start()
        ready.wait()
        return self

    def stop(self) -> None:
        """Stop serving, close every transport and end the loop thread."""
        if self._thread is None or self._loop is None:
            return
        loop = self._loop
        for server in self._servers:
            try:
                self._call(server.shutdown())
            except Exception:  # noqa: BLE001 - a transport that is already gone must not block the others
                pass
        self._servers.clear()

        def remove_readers() -> None:
            for fd in self._relay_fds:
                loop.remove_reader(fd)

        loop.call_soon_threadsafe(remove_readers)
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=_CALL_TIMEOUT_S)
        loop.close()
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds.clear()
        self._relay_fds.clear()
        self._thread = None
        self._loop = None

    def __enter__(self) -> RobotiqEmulator:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    # ------------------------------------------------------------------ transports
    def serve_tcp(self, host: str = "127.0.0.1", port: int = 0) -> tuple[str, int]:
        """Serve RTU frames over TCP; returns the (host, port) actually bound (port 0 picks a free one)."""
        from pymodbus.framer import FramerType
        from pymodbus.server import ModbusTcpServer

        async def make() -> tuple[str, int]:
            server = ModbusTcpServer(
                self._device(), framer=FramerType.RTU, address=(host, port), trace_packet=self._trace_packet
            )
            try:
                await server.serve_forever(background=True)
            except RuntimeError:  # pymodbus keeps the reason to itself: ask the OS
                raise DeviceError(
                    f"emulated gripper: cannot listen on {host}:{port} ({_bind_problem(host, port)})"
                ) from None
            self._servers.append(server)
            bound = server.transport.sockets[0].getsockname()
            return bound[0], bound[1]

        self.start()
        return self._call(make())

    def serve_pty(self) -> str:
        """Serve on a new pseudo-terminal; returns the device path a client opens (e.g. /dev/pts/7).

        Two pty pairs and a relay in the emulator's loop: the client opens one slave end, pymodbus's serial
        server the other, and the loop copies bytes between the two master ends. Both slave ends stay open
        here as well, so a client may close and reopen its end without the masters seeing a hang-up.
        """
        from pymodbus.framer import FramerType
        from pymodbus.server import ModbusSerialServer

        client_master, client_slave = os.openpty()
        server_master, server_slave = os.openpty()
        self._fds += [client_master, client_slave, server_master, server_slave]
        for fd in (client_slave, server_slave):
            tty.setraw(fd)
        for fd in (client_master, server_master):
            fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_NONBLOCK)
        client_path, server_path = os.ttyname(client_slave), os.ttyname(server_slave)

        async def make() -> None:
            loop = asyncio.get_running_loop()
            loop.add_reader(client_master, self._relay, client_master, server_master)
            loop.add_reader(server_master, self._relay, server_master, client_master)
            self._relay_fds += [client_master, server_master]
            server = ModbusSerialServer(
                self._device(),
                framer=FramerType.RTU,
                port=server_path,
                baudrate=_PTY_BAUD,
                trace_packet=self._trace_packet,
            )
            await server.serve_forever(background=True)
            self._servers.append(server)

        self.start()
        self._call(make())
        return client_path

    # ------------------------------------------------------------------ fault injection
    def drop_replies(self, count: int = 1) -> None:
        """Swallow the next `count` replies (the requests still take effect, as when a reply is lost)."""
        with self._lock:
            self._drop += count

    def corrupt_replies(self, count: int = 1) -> None:
        """Send the next `count` replies with a broken CRC."""
        with self._lock:
            self._corrupt += count

    def misaddress_replies(self, count: int = 1) -> None:
        """Send the next `count` replies from another slave id (with a valid CRC), as a second slave on the bus
        answering out of turn would: the driver must not take them for this gripper's."""
        with self._lock:
            self._misaddress += count

    def lose_requests(self, count: int = 1) -> None:
        """Ignore the next `count` requests addressed to this slave: nothing lands and nothing is answered, as
        when a request is garbled on the wire (unlike `drop_replies`, where the request still takes effect)."""
        with self._lock:
            self._lose += count

    def clear_injections(self) -> None:
        """Forget every pending reply or request fault and answer promptly again (a raised gFLT stays)."""
        with self._lock:
            self._drop = self._corrupt = self._misaddress = self._lose = 0
            self._delay_s = 0.0
            self._silent = False

    def delay_replies(self, seconds: float) -> None:
        """Answer every request `seconds` late (0 restores prompt replies)."""
        with self._lock:
            self._delay_s = max(0.0, float(seconds))

    def go_silent(self, silent: bool = True) -> None:
        """Receive nothing and answer nothing, like a cut cable; `go_silent(False)` reconnects."""
        with self._lock:
            self._silent = silent

    def raise_fault(self, code: int) -> None:
        """Make the gripper report gFLT `code` (major codes latch as on the real gripper)."""
        self.model.raise_fault(code)

    @property
    def requests(self) -> int:
        """Requests addressed to this slave so far (tests use it to prove that nothing was sent)."""
        with self._lock:
            return self._requests

    # ------------------------------------------------------------------ internals
    def _call(self, coroutine: Coroutine[Any, Any, Any]) -> Any:
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coroutine, self._loop).result(timeout=_CALL_TIMEOUT_S)

    def _device(self) -> Any:
        from pymodbus.simulator import DataType, SimData, SimDevice

        return SimDevice(
            id=self.slave_id,
            simdata=[
                SimData(COMMAND_ADDRESS, count=_BLOCK_REGISTERS, values=0, datatype=DataType.REGISTERS),
                SimData(
                    STATUS_ADDRESS,
                    count=_BLOCK_REGISTERS,
                    values=0,
                    datatype=DataType.REGISTERS,
                    readonly=True,
                ),
            ],
            action=self._action,
        )

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> Any:
        """Called by pymodbus before every access (FC23: once for the write, then once for the read)."""
        from pymodbus.constants import ExcCodes

        with self._lock:
            silent, delay_s = self._silent, self._delay_s
            first_call = set_values is not None or function_code != FC_READ_WRITE
            if first_call and not silent:
                self._requests += 1
                if self._lose:
                    self._lose -= 1
                    silent = True
        if silent:
            return ExcCodes.DEVICE_FAILURE  # nothing lands; the (exception) reply is suppressed
        if first_call and delay_s:
            await asyncio.sleep(delay_s)
        command_offset = COMMAND_ADDRESS - start_address
        if set_values is not None:
            if not COMMAND_ADDRESS <= address < COMMAND_ADDRESS + _BLOCK_REGISTERS:
                return ExcCodes.ILLEGAL_ADDRESS
            image = encode_command(self.model.command()) + [0] * (_BLOCK_REGISTERS - 3)
            first = address - COMMAND_ADDRESS
            image[first : first + len(set_values)] = [int(v) for v in set_values]
            self.model.write_command(image)
        else:
            registers[command_offset : command_offset + 3] = encode_command(self.model.command())
        status_offset = STATUS_ADDRESS - start_address
        registers[status_offset : status_offset + STATUS_REGISTERS] = self.model.registers()
        return None

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        """Filter outgoing frames: silence where a real gripper is silent, and inject reply faults."""
        if not sending:
            return data
        with self._lock:
            if self._silent or len(data) < 4 or data[0] != self.slave_id or data[1] & 0x80:
                return b""
            if self._drop:
                self._drop -= 1
                return b""
            if self._corrupt:
                self._corrupt -= 1
                return data[:-1] + bytes([data[-1] ^ 0xFF])
            if self._misaddress:
                self._misaddress -= 1
                return append_crc(bytes([self.slave_id % SLAVE_ID_HIGH + SLAVE_ID_LOW]) + data[1:-2])
        return data

    @staticmethod
    def _relay(source: int, destination: int) -> None:
        try:
            data = os.read(source, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO while no one holds the slave end: nothing to pass on
            return
        try:
            os.write(destination, data)
        except (BlockingIOError, InterruptedError):
            pass  # the other side is not reading: bytes lost, as on a wire


def _bind_problem(host: str, port: int) -> str:
    """Why binding `host:port` fails, in the OS's words."""
    try:
        with socket.socket() as probe:
            probe.bind((host, port))
    except OSError as exc:
        return exc.strerror or str(exc)
    return "the address could not be used"
