"""Claims held with flock, released by the kernel when their process dies (kill -9 included), each naming its
holder's pid inside the lock file:

- `DatasetLock`: `DATASET/.lock`, held by the one process writing a dataset, so that a second writer is refused
  and a reader (`validate`, `pack`) can say that a collection is writing instead of reporting its in-flight
  files as problems (`writer_pid`).
- `OutputLock`: `.NAME.lock` beside an output being written (a pack, an export), so that two runs writing one
  `--out` cannot interleave: the second is refused, and only the holder removes what a killed run left there.

flock belongs to an open file, so two writers of one process on the same dataset (a resume after a failed
write, a test) share one dataset lock: it is released when the last of them releases its hold.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import threading
from pathlib import Path
from types import TracebackType
from typing import Self

from gripkit.dataset.names import LOCK_FILE
from gripkit.errors import DataError

_GUARD = threading.Lock()
_HELD: dict[Path, tuple[int, int]] = {}
"""Datasets this process holds the lock of: resolved root -> (lock file descriptor, holds)."""
_CLAIMED: dict[Path, tuple[int, int]] = {}
"""Outputs this process has claimed: lock file path -> (lock file descriptor, holds)."""


class _Hold:
    """One hold on a lock that claims of one path within a process share (flock belongs to an open file): the
    first hold takes the lock (`_take`), the last gives it back (`_give_back`); `release` is idempotent."""

    def __init__(self, key: Path, holds: dict[Path, tuple[int, int]]) -> None:
        self._key = key
        self._holds = holds
        self._held = False
        with _GUARD:
            fd, count = holds.get(key) or (self._take(), 0)
            holds[key] = (fd, count + 1)
        self._held = True

    @property
    def held(self) -> bool:
        return self._held

    def release(self) -> None:
        if not self._held:
            return
        self._held = False
        with _GUARD:
            fd, count = self._holds.pop(self._key)
            if count > 1:
                self._holds[self._key] = (fd, count - 1)
            else:
                self._give_back(fd)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.release()

    def _take(self) -> int:
        """The locked file's descriptor, or the `DataError` naming who holds it."""
        raise NotImplementedError

    def _give_back(self, fd: int) -> None:
        os.close(fd)  # closing the file releases the flock


class DatasetLock(_Hold):
    """One hold on a dataset's lock: taken on construction (a `DataError` if another process holds it), given
    back by `release` (idempotent)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        super().__init__(root.resolve(), _HELD)

    def _take(self) -> int:
        fd = os.open(self.root / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _pid_in(fd)
            os.close(fd)
            raise DataError(f"{self.root}: another collection is writing to this dataset{_by(pid)}") from None
        _write_pid(fd)
        return fd


def writer_pid(root: Path) -> int | None:
    """The pid of another process holding `root`'s dataset lock (0 where it did not say), None if none does."""
    try:
        fd = os.open(Path(root) / LOCK_FILE, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None  # no lock file (never written by a collection) or unreadable: nobody to name
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _pid_in(fd)
            return None if pid == os.getpid() else pid  # this process's own writer is not another collection
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def refuse_while_written(root: Path, doing: str) -> None:
    """A `DataError` if a collection is writing the dataset at `root`: its in-flight files are not problems."""
    pid = writer_pid(root)
    if pid is not None:
        raise DataError(f"{root}: a collection is writing this dataset{_by(pid)}; {doing} it once it has finished")


class OutputLock(_Hold):
    """The claim on an output path while it is written: `.NAME.lock` beside it, flocked, removed on release. A
    claim of a path another process holds is a `DataError` naming the holder; within one process claims of a
    path nest (an exporter claims its output before validating, its staging again around the writing)."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.path = self.out.with_name(f".{self.out.name}.lock")
        super().__init__(self.path.parent.resolve() / self.path.name, _CLAIMED)

    def _take(self) -> int:
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise DataError(f"cannot write {self.path}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _pid_in(fd)
                os.close(fd)
                raise DataError(f"{self.out}: another gripkit run{_by(pid)} is writing this output; wait for it to "
                                "finish or choose another output folder", settings=("another output folder",)) from None
            try:  # the file may have been removed by a holder releasing it between our open and our flock
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                _write_pid(fd)
                return fd
            os.close(fd)

    def _give_back(self, fd: int) -> None:
        """The last hold removes the lock file (still holding it, so no other claim takes a file about to
        vanish), then lets go."""
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(fd)


def _write_pid(fd: int) -> None:
    with contextlib.suppress(OSError):  # the pid only improves a refusal's words
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)


def _pid_in(fd: int) -> int:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return 0
    return int(text) if text.isdigit() else 0


def _by(pid: int) -> str:
    return f" (pid {pid})" if pid else ""
