"""gripkit's figures, drawn one way: a recorded trial (`trial`), a closed-loop run (`run`), the loss curves of a
training run (`loss`) and the paper's Fig. 4 opening traces (`traces`), in one style (`style`), written by
`output` (formats, dpi, atomic saving, the install hint). matplotlib is an optional extra: nothing here imports it
until a figure is drawn."""

from gripkit.figures.output import (
           DEFAULT_DPI,
           DPI_RANGE,
           FORMATS,
           INSTALL_HINT,
           new_figure,
           plot_format,
           require_matplotlib,
           save_figure,
)

__all__ = ["DEFAULT_DPI", "DPI_RANGE", "FORMATS", "INSTALL_HINT", "new_figure",
           "plot_format", "require_matplotlib", "save_figure"]
