"""Putting a finished folder (or file) in the place of another, so that the place holds the old one or the whole
new one, whatever stops the swap.

The new one takes the name only once complete. What it replaces is first renamed aside to `.NAME.replaced` and
deleted only once the new one is in place; if the rename fails, it goes back. A swap killed between its two
renames leaves the place empty and the old one aside under its fixed name: `restore_replaced` (called by the next
run before it looks at the place) puts it back. Stdlib only.
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

from gripkit.files.atomic import fsync_folder

REPLACED_SUFFIX = ".replaced"


def replaced_path(path: Path) -> Path:
    """Where what a swap replaces waits until the new one is in place: `.NAME.replaced` beside it."""
    return path.with_name(f".{path.name}{REPLACED_SUFFIX}")


def restore_replaced(path: Path) -> bool:
    """Undo a swap killed between its renames: with nothing at `path` and its replaced one aside, put that back.
    True if it did."""
    aside = replaced_path(path)
    if occupied(aside) and not occupied(path):
        os.replace(aside, path)
        return True
    return False


def swap_into_place(new: Path, path: Path) -> None:
    """Give `new` the name `path`. Anything at `path` is moved aside first, comes back if the rename fails, and is
    deleted once `new` is in place; the rename is made durable. `OSError`s propagate: the caller words them."""
    aside = replaced_path(path)
    replacing = occupied(path)
    if occupied(aside) and not replacing:  # a stopped swap's old output, not put back: never deleted here
        raise FileExistsError(errno.EEXIST, f"the output it replaced waits aside in {aside}; put it back first")
    remove(aside)  # a finished earlier swap's leftover: the output it replaced, already replaced
    if replacing:
        os.replace(path, aside)
    try:
        os.replace(new, path)
    except OSError:
        if replacing:
            os.replace(aside, path)
        raise
    fsync_folder(path.parent)
    if replacing:
        remove(aside)


def remove(path: Path) -> None:
    """Delete a file, a link or a folder tree if there; what cannot be deleted is left (a leftover, not data)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink(missing_ok=True)
        except OSError:
            pass


def occupied(path: Path) -> bool:
    """Something is at `path`: a file, a folder, or a link (even a dangling one)."""
    return path.exists() or path.is_symlink()
