"""Durable file writes and checked JSON reads for the dataset folder: fsync of files and folders, atomic
replacement (a file is the old one or the whole new one, even after kill -9 or power loss), and JSON reads by
the bounded reader (`gripkit.files.safe_read`: regular files only, size, depth and frame records capped) whose
failures are one-line `DataError`s naming the file."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, cast

from gripkit.dataset.names import DATASET_FILE, FRAMES_FILE, TRIAL_FILE
from gripkit.errors import DataError
from gripkit.files.atomic import write_bytes, write_failed
from gripkit.files.safe_read import MIB, FileKind, load_json, read_bytes

MAX_FRAME_RECORDS = 1000
"""Frame records a frames.json may hold: ten times the 100 pairs a protocol may ask for per sub-trial."""
JSON_FILES = {
    DATASET_FILE: FileKind("a dataset description", 64 * MIB, DataError),
    TRIAL_FILE: FileKind("a trial description", MIB, DataError),
    FRAMES_FILE: FileKind("a sub-trial description", 8 * MIB, DataError, "frames", MAX_FRAME_RECORDS),
}
"""Each JSON file of the dataset and its caps: dataset.json is ~100 bytes a trial, trial.json ~1 kB, frames.json
~650 bytes a frame."""
JOURNAL = FileKind("a sub-trial journal", 8 * MIB, DataError)
"""frames.jsonl: a header line, then a frame record's line per pair (at most MAX_FRAME_RECORDS)."""
_OTHER_JSON = FileKind("a dataset JSON file", 8 * MIB, DataError)


def io_error(path: Path, exc: OSError) -> DataError:
    """The one-line error for a write that failed (ENOSPC, EACCES ...), naming the file."""
    return cast(DataError, write_failed(path, exc))


def write_fsynced(path: Path, data: bytes) -> None:
    """Write a new file and fsync it (the folder entry is made durable by the caller's `fsync_folder`)."""
    with open(path, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file of the dataset so that it is either the old one or the whole new one (`gripkit.files.atomic`);
    the writer rewrites its own JSON files as the dataset grows, so an existing file is replaced."""
    write_bytes(path, data, overwrite=True)


def json_bytes(data: Any) -> bytes:
    """The bytes of every JSON file of the dataset: indent 1, no NaN, one trailing newline."""
    return (json.dumps(data, indent=1, allow_nan=False) + "\n").encode()


def write_json_atomic(path: Path, data: Any) -> None:
    write_atomic(path, json_bytes(data))


def read_json(path: Path) -> Any:
    """Parse a JSON file of the dataset, bounded by its kind (`JSON_FILES`, by name); a missing, broken, oversized
    or too deeply nested one, or one that is not a regular file, is a `DataError` naming it."""
    kind = JSON_FILES.get(path.name, _OTHER_JSON)
    try:
        return load_json(read_bytes(path, kind).decode("utf-8"), path, kind)
    except FileNotFoundError:
        raise DataError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: broken JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None


def read_json_object(path: Path, what: str) -> dict[str, Any]:
    """`read_json` for a file that must hold one JSON object (trial.json, frames.json ...)."""
    data = read_json(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: not {what} (a JSON object), got {type(data).__name__}")
    return data
