"""A PNG's structure checked before it is decoded: what it declares must be affordable and what it holds intact.

Two costs come from handing a file straight to OpenCV. A 1 MB PNG can declare 20000×20000 pixels: libpng
allocates the 1.2 GB image before it finds the data short (2.4 GB peak was measured). And a damaged file
makes libpng print its own "libpng error: …" line on stderr before gripkit's one line. So the IHDR size is
compared with a cap first, then every chunk's CRC and the image data's inflated length are checked with
zlib (bounded by the declared size); only a file that passes is decoded, and then libpng has nothing to say.
"""

from __future__ import annotations

import struct
import zlib

from gripkit.errors import DataError
from gripkit.files.safe_read import MIB, FileKind

SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_WIDTH, MAX_HEIGHT = 1280, 960
"""Four times a GelSight Mini frame (320×240) per side: a dataset image larger than this is not a frame."""
PNG_FILE = FileKind("a dataset image", 16 * MIB, DataError)
"""Read only from a regular file (a FIFO named like a frame would block the reader) of at most 16 MiB: the
largest image allowed, 16-bit RGBA, stored uncompressed, is under 10 MiB."""
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
"""Samples per pixel of each PNG colour type (grey, RGB, palette, grey+alpha, RGBA)."""


def png_problem(data: bytes) -> str | None:
    """What is wrong with the PNG `data` (None if it may be decoded): not a PNG, too large, damaged."""
    if not data.startswith(SIGNATURE):
        return "not a PNG file"
    chunks = _chunks(data)
    if isinstance(chunks, str):
        return chunks
    if not chunks or chunks[0][0] != b"IHDR" or len(chunks[0][1]) != 13:
        return "damaged PNG (no IHDR header first)"
    width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    if not (0 < width <= MAX_WIDTH and 0 < height <= MAX_HEIGHT):
        return (
            f"PNG declares {width}x{height} pixels, more than the {MAX_WIDTH}x{MAX_HEIGHT} any tactile frame "
            "has (not decoded)"
        )
    if colour not in _CHANNELS or depth not in (1, 2, 4, 8, 16):
        return f"damaged PNG (colour type {colour}, bit depth {depth})"
    if chunks[-1][0] != b"IEND":
        return "truncated PNG (no end chunk)"
    compressed = b"".join(body for kind, body in chunks if kind == b"IDAT")
    expected = None if interlace else height * (1 + (width * _CHANNELS[colour] * depth + 7) // 8)
    return _inflate_problem(compressed, expected, height * (1 + (width * 4 * 16 + 7) // 8))


def _chunks(data: bytes) -> list[tuple[bytes, bytes]] | str:
    """(type, body) of every chunk up to IEND, each CRC checked; a string says what is broken."""
    chunks: list[tuple[bytes, bytes]] = []
    at = len(SIGNATURE)
    while at < len(data):
        if at + 12 > len(data):
            return "truncated PNG (a chunk is cut short)"
        (length,) = struct.unpack(">I", data[at:at + 4])
        kind, end = data[at + 4:at + 8], at + 12 + length
        if end > len(data):
            return "truncated PNG (a chunk is cut short)"
        body = data[at + 8:at + 8 + length]
        (crc,) = struct.unpack(">I", data[end - 4:end])
        if zlib.crc32(kind + body) != crc:
            return f"damaged PNG (chunk {kind.decode('latin-1')!r} fails its CRC)"
        chunks.append((kind, body))
        at = end
        if kind == b"IEND":
            break
    return chunks


def _inflate_problem(compressed: bytes, expected: int | None, ceiling: int) -> str | None:
    """Inflate the image data, never past `ceiling` bytes; it must end cleanly at `expected` (if known)."""
    inflater = zlib.decompressobj()
    try:
        size = len(inflater.decompress(compressed, ceiling + 1))
    except zlib.error as exc:
        return f"damaged PNG (image data does not inflate: {exc})"
    if inflater.unconsumed_tail:
        return "damaged PNG (image data inflates past its declared size)"
    if not inflater.eof:
        return "truncated PNG (image data ends early)"
    if expected is not None and size != expected:
        return f"damaged PNG (image data holds {size} bytes, its header needs {expected})"
    return None
