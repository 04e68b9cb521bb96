"""The one bounded reader for every TOML and JSON file the tools read (protocols, presets, rig files, calibrations,
the simulation's catalog, LeTac labels, a dataset's JSON) and for the dataset's images.

A file named on the command line or found in a dataset folder can be anything: a FIFO (reading it blocks for
ever), /dev/zero (reading it fills memory), a 50,000-deep nest of brackets (the parsers recurse until Python
gives up), a frames.json of 100,000 records. So a file is read only if `stat` says it is a regular file, it is
opened non-blocking, no more than its kind's size cap is read, the parsed value may nest only MAX_DEPTH deep,
and a kind with records caps their count. Each refusal is one line naming the file, in the kind's error class
(`ConfigError` for settings, `DataError` for data). Missing files and parse errors pass through as the
standard library raises them, so that each caller keeps its own words for those.
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gripkit.errors import GripkitError

MAX_DEPTH = 32
"""Nesting any file may have (arrays and tables in each other): ours nest at most 5 deep."""
KIB, MIB = 1024, 1024 * 1024


@dataclass(frozen=True)
class FileKind:
    """What a file is, for its bounds and its refusals: "a protocol file" (the words of the refusal), its size
    cap, the error class of its refusals and, for a file of records, the key of their list and their cap."""

    what: str
    max_bytes: int
    error: type[GripkitError]
    records_key: str | None = None
    max_records: int = 0


def read_bytes(path: Path, kind: FileKind) -> bytes:
    """The whole file, if it is a regular file of at most `kind.max_bytes`; FileNotFoundError and other OSErrors
    of opening and reading pass through."""
    path = Path(path)
    _check_regular(path, os.stat(path).st_mode, kind)  # before opening: opening a FIFO would block
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        info = os.fstat(fd)
        _check_regular(path, info.st_mode, kind)  # what was opened, should it have been swapped since
        if info.st_size > kind.max_bytes:
            raise kind.error(f"{path}: {info.st_size} bytes, more than the {_size(kind.max_bytes)} {kind.what} "
                             "may hold; not read")
        chunks, size = [], 0
        while size <= kind.max_bytes:
            chunk = os.read(fd, min(MIB, kind.max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    finally:
        os.close(fd)
    if size > kind.max_bytes:  # it grew while read
        raise kind.error(f"{path}: more than the {_size(kind.max_bytes)} {kind.what} may hold; not read")
    return b"".join(chunks)


def read_text(path: Path, kind: FileKind) -> str:
    """`read_bytes` decoded as UTF-8 (UnicodeDecodeError passes through)."""
    return read_bytes(path, kind).decode("utf-8")


def load_toml(text: str, path: Path, kind: FileKind) -> dict[str, Any]:
    """Parse TOML text read from `path`; tomllib.TOMLDecodeError passes through, a nest too deep is refused."""
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib recurses per level of inline arrays and tables
        raise _too_deep(path, kind) from None
    return _bounded(data, path, kind)


def load_json(text: str | bytes, path: Path, kind: FileKind) -> Any:
    """Parse JSON read from `path`; json.JSONDecodeError passes through, a nest too deep or too many records is
    refused."""
    try:
        data = json.loads(text)
    except RecursionError:
        raise _too_deep(path, kind) from None
    return _bounded(data, path, kind)


def read_toml(path: Path, kind: FileKind) -> dict[str, Any]:
    """`read_text` then `load_toml`."""
    return load_toml(read_text(path, kind), path, kind)


def read_json(path: Path, kind: FileKind) -> Any:
    """`read_bytes` then `load_json` (UnicodeDecodeError passes through)."""
    return load_json(read_bytes(path, kind).decode("utf-8"), path, kind)


def _check_regular(path: Path, mode: int, kind: FileKind) -> None:
    if stat.S_ISREG(mode):
        return
    what = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a character device"
            if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode) else "a socket"
            if stat.S_ISSOCK(mode) else "not a file")
    raise kind.error(f"{path}: {what}, not a regular file; not read as {kind.what}")


def _bounded(data: Any, path: Path, kind: FileKind) -> Any:
    """`data` itself, once its depth and (for a file of records) their count are within the kind's caps."""
    if kind.records_key is not None and isinstance(data, dict):
        records = data.get(kind.records_key)
        if isinstance(records, list) and len(records) > kind.max_records:
            raise kind.error(f"{path}: {len(records)} records in {kind.records_key!r}, more than the "
                             f"{kind.max_records} {kind.what} may hold; not read")
    level, depth = [data] if isinstance(data, dict | list) else [], 0
    while level:  # iterative: the value may be as deep as the parser allowed
        depth += 1
        if depth > MAX_DEPTH:
            raise _too_deep(path, kind)
        level = [child for value in level for child in (value.values() if isinstance(value, dict) else value)
                 if isinstance(child, dict | list)]
    return data


def _too_deep(path: Path, kind: FileKind) -> GripkitError:
    return kind.error(f"{path}: nested more than {MAX_DEPTH} levels deep, deeper than {kind.what} may nest; "
                      "not read")


def _size(count: int) -> str:
    return f"{count // MIB} MiB" if count >= MIB else f"{count // KIB} KiB"
