"""Symbolic links that lead out of a dataset folder.

The writer never makes a link, so a link in a dataset was put there by hand or by a hostile archive. One
that stays inside the folder is harmless; one that leaves it would make `validate` vouch for, and `pack`
copy into a training file, whatever it points at (another user's data, /dev/zero, a file that changes).
"""

from __future__ import annotations

import os
from pathlib import Path


def links_leaving(root: Path) -> list[tuple[Path, str]]:
    """Every symlink under `root` (links to folders are not followed) whose target resolves outside it, with
    that target as the link states it; in walking order."""
    root = Path(root)
    top = root.resolve()
    found: list[tuple[Path, str]] = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        for name in sorted(dirs) + sorted(files):
            path = Path(folder) / name
            if path.is_symlink() and not path.resolve().is_relative_to(top):
                found.append((path, os.readlink(path)))
        dirs.sort()
    return found


def first_link_leaving(root: Path) -> str | None:
    """A one-line description of the first link leaving `root`, or None."""
    found = links_leaving(root)
    if not found:
        return None
    path, target = found[0]
    more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
    return f"{path} is a symbolic link to {target}, outside the dataset folder {root}{more}"
