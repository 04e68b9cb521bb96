"""Atomic file writes: a file is the old one or the whole new one, even after kill -9, Ctrl-C or power loss.

The new bytes go to `.NAME.tmp` beside the file (same folder, so the rename cannot cross a filesystem), are
fsynced, take the file's name by a rename, and the folder is fsynced so the rename itself survives a power loss.
An existing file is replaced only when the caller asks (`overwrite=True`); otherwise the rename is a hard link,
which the kernel refuses if the name is taken meanwhile, so two writers can never silently replace each other.
Every failure is one line, `cannot write PATH: REASON`, of the error class the caller names. Stdlib only.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

from gripkit.errors import DataError, GripkitError

TEMPORARY_SUFFIX = ".tmp"


def temporary_path(path: Path) -> Path:
    """Where the new bytes of `path` are staged: `.NAME.tmp` in the same folder."""
    return path.with_name(f".{path.name}{TEMPORARY_SUFFIX}")


def is_temporary(name: str) -> bool:
    """A staged write's file name (what a killed writer leaves; the old file is still whole beside it)."""
    return name.startswith(".") and name.endswith(TEMPORARY_SUFFIX)


def fsync_folder(folder: Path) -> None:
    """Make a rename or a new entry inside `folder` durable."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_failed(path: Path, reason: OSError | str, error: type[GripkitError] = DataError) -> GripkitError:
    """The one wording of a failed write, naming the file."""
    if isinstance(reason, OSError):
        reason = reason.strerror or str(reason)
    return error(f"cannot write {path}: {reason}")


@contextlib.contextmanager
def atomic_path(
    path: Path, *, overwrite: bool = False, error: type[GripkitError] = DataError
) -> Iterator[Path]:
    """Yield the temporary path of `path` for a writer that needs a file name (h5py, savefig, np.savez); on a
    clean exit fsync it and give it `path`'s name, on any error or stop remove it. `OSError`s of the body and
    of the move become one `error` line naming `path`."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        tmp.unlink(missing_ok=True)  # a killed earlier write's leftover: ours by its name
        yield tmp
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        _place(tmp, path, overwrite, error)
        fsync_folder(path.parent)
    except OSError as exc:
        raise write_failed(path, exc, error) from None
    finally:  # gone after the rename; a failed or stopped write leaves nothing behind
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def write_bytes(
    path: Path, data: bytes, *, overwrite: bool = False, error: type[GripkitError] = DataError
) -> Path:
    """Write `data` as the file `path`, atomically (see the module); `path` is returned."""
    with atomic_path(path, overwrite=overwrite, error=error) as tmp, open(tmp, "wb") as handle:
        handle.write(data)
    return Path(path)


def write_text(
    path: Path, text: str, *, overwrite: bool = False, error: type[GripkitError] = DataError
) -> Path:
    """`write_bytes` of `text` as UTF-8."""
    return write_bytes(path, text.encode("utf-8"), overwrite=overwrite, error=error)


_NO_LINKS = {errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK}
"""What a filesystem without hard links (FAT, some network shares) answers to link(2)."""


def _place(tmp: Path, path: Path, overwrite: bool, error: type[GripkitError]) -> None:
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # refused by the kernel if `path` exists, even one created a moment ago
    except FileExistsError:
        raise write_failed(path, "it already exists (not replaced)", error) from None
    except OSError as exc:
        if exc.errno not in _NO_LINKS:
            raise
        if path.exists() or path.is_symlink():
            raise write_failed(path, "it already exists (not replaced)", error) from None
        os.rename(tmp, path)
