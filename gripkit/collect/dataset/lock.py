"""The dataset's writer lock: `DATASET/.lock`, held with flock by the one process writing there, so that a
second process is refused. kill -9 releases it with the process.

flock belongs to an open file, so two writers of one process on the same dataset (a resume after a failed
write, a test) share one lock: it is released when the last of them releases its hold.
"""

from __future__ import annotations

import fcntl
import os
import threading
from pathlib import Path

from ...errors import DataError
from .names import LOCK_FILE

_GUARD = threading.Lock()
_HELD: dict[Path, tuple[int, int]] = {}
"""Datasets this process holds the lock of: resolved root -> (lock file descriptor, holds)."""


class DatasetLock:
    """One hold on a dataset's lock: taken on construction (a `DataError` if another process holds it), given
    back by `release` (idempotent)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._key = root.resolve()
        self._held = False
        with _GUARD:
            fd, holds = _HELD.get(self._key) or (self._take(), 0)
            _HELD[self._key] = (fd, holds + 1)
        self._held = True

    @property
    def held(self) -> bool:
        return self._held

    def release(self) -> None:
        if not self._held:
            return
        self._held = False
        with _GUARD:
            fd, holds = _HELD.pop(self._key)
            if holds > 1:
                _HELD[self._key] = (fd, holds - 1)
            else:
                os.close(fd)  # closing the file releases the flock

    def _take(self) -> int:
        fd = os.open(self.root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DataError(f"{self.root}: another collection is writing to this dataset") from None
        return fd
