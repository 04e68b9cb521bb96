"""A JPEG's declared size checked before it is decoded, as PNGs are (`dataset/png_check.py`): a 30 KB JPEG
can declare 30000×30000 pixels, and libjpeg allocates the 2.6 GB image before it finds the data short."""

from __future__ import annotations

import struct

from gripkit.dataset.png_check import MAX_HEIGHT, MAX_WIDTH

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
"""Start-of-frame markers (baseline, extended, progressive, lossless, with or without arithmetic coding)."""
_STANDALONE = {0x01, *range(0xD0, 0xD8)}
"""Markers without a length field (TEM, RSTn)."""


def jpeg_size(data: bytes) -> tuple[int, int] | str:
    """(width, height) the JPEG `data` declares in its frame header, or a string saying what is wrong."""
    if not data.startswith(b"\xff\xd8"):
        return "not a JPEG file"
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            return "damaged JPEG (no marker where one belongs)"
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in _STANDALONE:
            at += 2
            continue
        (length,) = struct.unpack(">H", data[at + 2 : at + 4])
        if length < 2 or at + 2 + length > len(data):
            return "truncated JPEG (a header segment is cut short)"
        if marker in _SOF:
            if length < 8:
                return "damaged JPEG (short frame header)"
            height, width = struct.unpack(">HH", data[at + 5 : at + 9])
            return (width, height)
        if marker == 0xDA:  # start of scan before any frame header
            return "damaged JPEG (image data before its frame header)"
        at += 2 + length
    return "truncated JPEG (no frame header)"


def jpeg_problem(data: bytes) -> str | None:
    """What is wrong with the JPEG `data` before decoding (None if it may be decoded): not a JPEG, damaged
    headers, or a declared size no tactile frame has."""
    size = jpeg_size(data)
    if isinstance(size, str):
        return size
    width, height = size
    if not (0 < width <= MAX_WIDTH and 0 < height <= MAX_HEIGHT):
        return (
            f"JPEG declares {width}x{height} pixels, not a tactile frame's (at most {MAX_WIDTH}x{MAX_HEIGHT}; "
            "not decoded)"
        )
    return None
