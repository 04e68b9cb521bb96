"""The one rule for every file a command writes: checked before anything runs, never overwritten unasked.

A trained bundle, a pack or a tick log can be weeks of work; a typo in `--out` must not replace it. Parent
folders are not created either: a missing folder is more often a mistyped path than a wish.
"""

from __future__ import annotations

from pathlib import Path

from gripkit.errors import UsageError


def check_output_file(path: Path, option: str, *, force: bool, suffix: str | None = None) -> None:
    """Refuse `path` (given as `option`) if it is a folder, its folder does not exist, it has the wrong suffix,
    or it exists and `force` is not set."""
    if path.is_dir():
        raise UsageError(f"{option} {path} is a folder, not a file")
    if suffix is not None and path.suffix.lower() != suffix:
        raise UsageError(f"{option} {path} must end in {suffix}")
    if path.parent.exists() and not path.parent.is_dir():
        raise UsageError(f"{option} {path}: {path.parent} is not a folder")
    if not path.parent.is_dir():
        raise UsageError(f"{option} {path}: folder {path.parent} does not exist (gripkit does not create it)")
    if (path.exists() or path.is_symlink()) and not force:
        raise UsageError(f"{option} {path} already exists; pass --force to overwrite it")


def check_dpi(dpi: int, option: str = "--dpi") -> None:
    from gripkit.figures.output import DPI
    from gripkit.params import check_flag

    check_flag(DPI, dpi, option)


def check_plot_file(path: Path, option: str, *, force: bool) -> None:
    """Everything that would stop the figure being written, checked before any work: the extension, the
    folder, an existing file without `force`, a path that cannot be opened for writing, and matplotlib."""
    from gripkit.figures import plot_format, require_matplotlib

    plot_format(path, option)
    check_output_file(path, option, force=force)
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {path} cannot be written: {exc.strerror or exc}") from None
    if not existed:
        path.unlink(missing_ok=True)
    require_matplotlib()
