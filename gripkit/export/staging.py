"""Where an export is written: beside its final place under a hidden name, renamed there only once complete,
so that a failure, a full disk or Ctrl-C leaves nothing half-written and an existing export is replaced (with
`--force`) only by a complete one. The output is claimed first (`OutputLock`): a second run writing the same
`--out` is refused before it touches anything, so neither removes the other's export in flight."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gripkit.dataset.lock import OutputLock
from gripkit.errors import DataError, UsageError
from gripkit.files.atomic import write_failed
from gripkit.files.swap import occupied, remove, restore_replaced, swap_into_place
from gripkit.interrupts import check_stop


def check_output_folder(path: Path, option: str, *, force: bool) -> None:
    """Refuse `path` (given as `option`) if it is a file, its folder does not exist, or it exists unforced."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} is a file, not a folder")
    if not path.parent.is_dir():
        raise UsageError(f"{option} {path}: folder {path.parent} does not exist (gripkit does not create it)")
    if (path.exists() or path.is_symlink()) and not force:
        raise UsageError(f"{option} {path} already exists; choose to replace it", settings=("replace it",))


def check_outside(out: Path, root: Path) -> None:
    """An export inside the dataset folder would be read back as part of it; one replacing a folder that holds
    the dataset (`--out ..` with --force) would delete the dataset it was made from."""
    if out.resolve().is_relative_to(root.resolve()):
        raise UsageError(f"{out}: write the export outside the dataset folder {root}")
    if root.resolve().is_relative_to(out.resolve()):
        raise UsageError(f"{out} holds the dataset folder {root}: replacing it would delete the dataset; "
                         "write the export elsewhere")


@contextmanager
def staged(out: Path, *, force: bool = False) -> Iterator[Path]:
    """Claim `out`, then yield a fresh temporary path beside it (nothing there yet) to write the file or folder
    into; on a clean exit move it to `out`, and on any error or stop remove it. What is at `out` is replaced only
    with `force` (else, should it have appeared meanwhile, the export is refused and nothing is replaced)."""
    with OutputLock(out):
        yield from _staged(out, force)


def _staged(out: Path, force: bool) -> Iterator[Path]:
    tmp = out.with_name(f".{out.name}.partial")
    try:
        if restore_replaced(out) and not force:  # a run killed between its renames: its old export is back
            raise DataError(f"{out}: already exists (an earlier export's, put back); choose to replace it",
                            settings=("replace it",))
        remove(tmp)  # what an earlier killed run left: ours by its name, and ours by the claim
        yield tmp
        check_stop()
        if not tmp.exists():
            raise DataError(f"{out}: the export wrote nothing")
        _fsync(tmp)
        if occupied(out) and not force:
            raise DataError(f"{out}: appeared while this export was written; not replaced (choose to replace it)",
                            settings=("replace it",))
        swap_into_place(tmp, out)  # only now, with the new export complete
    except OSError as exc:
        raise write_failed(out, exc) from None
    finally:
        remove(tmp)


def _fsync(path: Path) -> None:
    """Flush a written file, or every file of a written folder, before the rename makes it the export."""
    files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    for file in files:
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
