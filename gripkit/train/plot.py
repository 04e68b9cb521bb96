"""The loss curves of a run (the paper's Fig. 5), drawn by `gripkit.figures.loss` (torch-free, like this module)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from gripkit.errors import DataError, UsageError

if TYPE_CHECKING:
    from gripkit.train.trainer import EpochRecord


def plot_history(history: Sequence[EpochRecord], out: Path, *, title: str) -> Path:
    """Write the figure (format by extension: .png, .pdf, .svg) atomically; a write that fails is a DataError."""
    from gripkit.figures import save_figure
    from gripkit.figures.loss import loss_figure

    try:
        return save_figure(loss_figure(history, title=title), out, dpi=120)
    except UsageError as exc:  # training has finished: a plot that cannot be written is the run's data error
        raise DataError(str(exc)) from None
