"""Where gripkit's matplotlib figures meet the file system: the formats, the dpi, the one install hint.

matplotlib is an optional extra (`plot`, `train`), so it is imported here only when a figure is drawn, and a
missing one is a one-line `UsageError` naming the extra. Figures are built as `matplotlib.figure.Figure`
objects, never through pyplot: nothing is registered with a GUI backend, no window can open, and a figure is
freed when it goes out of scope. Saving picks matplotlib's Agg (PNG), PDF or SVG canvas by the file's
extension, so no display is ever needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from gripkit.errors import UsageError
from gripkit.params import Param

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
INSTALL_HINT = "pip install 'gripkit[plot]'"
DEFAULT_DPI = 100
"""At 100 dpi a 12-inch-wide figure is 1200 px: the size `gripkit replay --plot` has always written."""
DPI_RANGE = (20, 1200)
"""Below 20 dpi text is illegible; above 1200 a 12-inch figure is a 14,400 px wide PNG."""
DPI = Param(int, "dpi", DEFAULT_DPI, "Resolution of a .png (and of images inside a .pdf/.svg).", "dpi",
            low=DPI_RANGE[0], high=DPI_RANGE[1])
"""The --dpi of `gripkit plot` and `gripkit replay --plot` (built from it; this module loads no matplotlib)."""


def new_figure(width_in: float, height_in: float) -> Figure:
    """An empty figure of the given size in inches (matplotlib imported here, and only here)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError(f"plots are drawn with matplotlib, which is not installed: {INSTALL_HINT}") from None
    return Figure(figsize=(width_in, height_in), layout="constrained")


def require_matplotlib() -> None:
    """Refuse at once, before a rig moves or a dataset is read, when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(f"plots are drawn with matplotlib, which is not installed: {INSTALL_HINT}") from None


def plot_format(path: Path, option: str = "plot file") -> str:
    """The matplotlib format of `path` by its extension; anything else is one line naming the three."""
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise UsageError(f"{option} {path} must end in .png, .pdf or .svg")
    return fmt


def save_figure(figure: Figure, path: Path, *, dpi: int = DEFAULT_DPI) -> Path:
    """Write the figure in the format its extension names, atomically: a full disk or a Ctrl-C never leaves
    half a file where an old figure was. Dates are left out of PDF and SVG so the same data gives the same file."""
    path = Path(path)
    fmt = plot_format(path)
    low, high = DPI_RANGE
    if isinstance(dpi, bool) or not isinstance(dpi, int) or not low <= dpi <= high:
        raise UsageError(f"cannot write plot {path}: dpi {dpi!r} is not a whole number in {low}..{high}")
    if not path.parent.is_dir():
        raise UsageError(f"cannot write plot {path}: folder {path.parent} does not exist")
    metadata = {"png": {"Software": None}, "pdf": {"CreationDate": None}, "svg": {"Date": None}}[fmt]
    from gripkit.files.atomic import atomic_path  # when a figure is saved, not when `--help` builds `--dpi`

    with atomic_path(path, overwrite=True, error=UsageError) as temporary:
        figure.savefig(temporary, format=fmt, dpi=dpi, metadata=metadata)
    return path
