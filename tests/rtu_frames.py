"""Whole Modbus-RTU frames for FC03/FC04/FC16/FC23, built and parsed byte by byte.

The driver talks through pymodbus and never builds a frame; these let the tests check our understanding of
the wire format against the manual's reference frames, speak raw RTU to the emulator, and read what the
driver put on the wire.
"""

from __future__ import annotations

import struct

from gripkit.drivers.robotiq.codec import (
    FC_READ_HOLDING,
    FC_READ_INPUT,
    FC_READ_WRITE,
    FC_WRITE_MULTIPLE,
    append_crc,
    check_crc,
)
from gripkit.errors import DeviceError


class FrameError(DeviceError, ValueError):
    """A byte string that is not the expected Modbus-RTU frame (length, function code or CRC).

    A `DeviceError` (what a device sent, or what reached it, is garbage) and still a `ValueError`, as it was."""


def _pack_registers(values: list[int]) -> bytes:
    return struct.pack(f">{len(values)}H", *values)


def _unpack_registers(data: bytes) -> list[int]:
    return list(struct.unpack(f">{len(data) // 2}H", data))


def _open_frame(frame: bytes, function_code: int, length: int | None = None) -> tuple[int, bytes]:
    """Check CRC, length and function code; return (slave id, body without id, function code and CRC)."""
    if len(frame) < 4 or not check_crc(frame):
        raise FrameError(f"bad CRC or short frame: {frame.hex(' ')}")
    if length is not None and len(frame) != length:
        raise FrameError(f"expected a {length}-byte frame, got {len(frame)}: {frame.hex(' ')}")
    if frame[1] != function_code:
        raise FrameError(f"expected function code 0x{function_code:02X}, got 0x{frame[1]:02X}")
    return frame[0], frame[2:-2]


def _need(body: bytes, length: int, frame: bytes) -> None:
    if len(body) < length:
        raise FrameError(f"frame too short for its function code: {frame.hex(' ')}")


def build_write_request(slave_id: int, address: int, values: list[int]) -> bytes:
    """FC16 write multiple registers request."""
    body = struct.pack(">BBHHB", slave_id, FC_WRITE_MULTIPLE, address, len(values), 2 * len(values))
    return append_crc(body + _pack_registers(values))


def parse_write_request(frame: bytes) -> tuple[int, int, list[int]]:
    """(slave id, address, values) of an FC16 request."""
    slave_id, body = _open_frame(frame, FC_WRITE_MULTIPLE)
    _need(body, 5, frame)
    address, count, byte_count = struct.unpack(">HHB", body[:5])
    if byte_count != 2 * count or len(body) != 5 + byte_count:
        raise FrameError(f"FC16 request byte count {byte_count} does not match {count} registers")
    return slave_id, address, _unpack_registers(body[5:])


def build_write_response(slave_id: int, address: int, count: int) -> bytes:
    """FC16 reply: echoes the address and register count."""
    return append_crc(struct.pack(">BBHH", slave_id, FC_WRITE_MULTIPLE, address, count))


def parse_write_response(frame: bytes) -> tuple[int, int, int]:
    """(slave id, address, count) of an FC16 reply."""
    slave_id, body = _open_frame(frame, FC_WRITE_MULTIPLE, 8)
    address, count = struct.unpack(">HH", body)
    return slave_id, address, count


def build_read_request(slave_id: int, address: int, count: int, function_code: int = FC_READ_INPUT) -> bytes:
    """FC04 (input registers, default) or FC03 (holding registers) read request."""
    if function_code not in (FC_READ_INPUT, FC_READ_HOLDING):
        raise ValueError(f"read function code must be 3 or 4, got {function_code}")
    return append_crc(struct.pack(">BBHH", slave_id, function_code, address, count))


def parse_read_request(frame: bytes) -> tuple[int, int, int, int]:
    """(slave id, function code, address, count) of an FC03/FC04 request."""
    if len(frame) < 2 or frame[1] not in (FC_READ_INPUT, FC_READ_HOLDING):
        raise FrameError(f"not an FC03/FC04 request: {frame.hex(' ')}")
    slave_id, body = _open_frame(frame, frame[1], 8)
    address, count = struct.unpack(">HH", body)
    return slave_id, frame[1], address, count


def build_read_response(slave_id: int, values: list[int], function_code: int = FC_READ_INPUT) -> bytes:
    """FC03/FC04/FC23 reply carrying register values."""
    return append_crc(struct.pack(">BBB", slave_id, function_code, 2 * len(values)) + _pack_registers(values))


def parse_read_response(frame: bytes, function_code: int = FC_READ_INPUT) -> tuple[int, list[int]]:
    """(slave id, values) of an FC03/FC04/FC23 reply."""
    slave_id, body = _open_frame(frame, function_code)
    if not body or body[0] != len(body) - 1 or body[0] % 2:
        raise FrameError(f"reply byte count does not match its length: {frame.hex(' ')}")
    return slave_id, _unpack_registers(body[1:])


def build_read_write_request(
    slave_id: int, read_address: int, read_count: int, write_address: int, values: list[int]
) -> bytes:
    """FC23 read/write multiple registers request (the write happens before the read)."""
    head = struct.pack(
        ">BBHHHHB",
        slave_id,
        FC_READ_WRITE,
        read_address,
        read_count,
        write_address,
        len(values),
        2 * len(values),
    )
    return append_crc(head + _pack_registers(values))


def parse_read_write_request(frame: bytes) -> tuple[int, int, int, int, list[int]]:
    """(slave id, read address, read count, write address, values) of an FC23 request."""
    slave_id, body = _open_frame(frame, FC_READ_WRITE)
    _need(body, 9, frame)
    read_address, read_count, write_address, write_count, byte_count = struct.unpack(">HHHHB", body[:9])
    if byte_count != 2 * write_count or len(body) != 9 + byte_count:
        raise FrameError(f"FC23 request byte count {byte_count} does not match {write_count} registers")
    return slave_id, read_address, read_count, write_address, _unpack_registers(body[9:])
