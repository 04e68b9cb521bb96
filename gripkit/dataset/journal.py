"""The journal of a sub-trial in flight (`.sub_k.partial/frames.jsonl`): a header line, then one JSON line per
pair, appended only after both of the pair's PNGs are fsynced. What it lists is what survives a kill."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import JOURNAL, MAX_FRAME_RECORDS, io_error
from gripkit.dataset.names import JOURNAL_FILE
from gripkit.dataset.records import SubTrialHeader
from gripkit.errors import DataError
from gripkit.files.atomic import fsync_folder
from gripkit.files.safe_read import load_json, read_bytes


def start_journal(folder: Path, header: SubTrialHeader) -> int:
    """Create `folder` (the sub-trial's `.partial` folder) and its journal with the header line; return the
    journal's file descriptor, open for appending."""
    journal = folder / JOURNAL_FILE
    try:
        folder.mkdir()
        fd = os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError as exc:
        raise io_error(journal, exc) from None
    try:
        os.write(fd, (json.dumps(header.to_json()) + "\n").encode())
        fsync_folder(folder.parent)
    except OSError as exc:
        os.close(fd)
        raise io_error(journal, exc) from None
    return fd


def journal_line(record: FrameRecord) -> bytes:
    """The line that says a pair is on disk."""
    return (json.dumps(record.to_json(), allow_nan=False) + "\n").encode()


def read_journal(path: Path) -> tuple[dict[str, Any] | None, list[FrameRecord]]:
    """The header and the pairs of a sub-trial journal; a torn last line (killed mid-write) is ignored."""
    try:
        lines = read_bytes(path, JOURNAL).splitlines()  # bounded: a FIFO or /dev/zero is refused unread
    except FileNotFoundError:
        return None, []
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc})") from None
    if len(lines) > MAX_FRAME_RECORDS + 1:
        raise DataError(f"{path}: {len(lines) - 1} frame records, more than the {MAX_FRAME_RECORDS} a sub-trial "
                        "may hold; not read")
    header: dict[str, Any] | None = None
    records: list[FrameRecord] = []
    for number, line in enumerate(lines):
        try:
            entry = load_json(line, path, JOURNAL)
            if number == 0:
                header = dict(entry)
            else:
                records.append(FrameRecord.from_json(entry))
        except (ValueError, KeyError, TypeError):
            if number < len(lines) - 1:
                raise DataError(f"{path}: broken line {number + 1}") from None
    return header, records
