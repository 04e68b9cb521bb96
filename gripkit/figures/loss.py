"""The loss curves of a training run (the paper's Fig. 5): training and validation loss, and each agent's
terminal error, by epoch. Torch-free: it reads the epoch records' numbers only (`gripkit.train.plot` calls it)."""

from __future__ import annotations

import typing
from collections.abc import Sequence

from gripkit.figures import style
from gripkit.figures.output import new_figure

if typing.TYPE_CHECKING:
    from matplotlib.figure import Figure


class Epoch(typing.Protocol):
    """What the figure reads of an epoch (`gripkit.train.trainer.EpochRecord` has it)."""

    epoch: int
    train_loss: float
    val_loss: float
    train_terminal_mae_mm: list[float]
    val_terminal_mae_mm: list[float]


def loss_figure(history: Sequence[Epoch], *, title: str) -> Figure:
    """Two panels: the loss (log scale) and each agent's terminal error, validation solid, training dashed; the
    axes are labelled "loss" and "error"."""
    epochs = [r.epoch for r in history]
    figure = new_figure(11.0, 3.8)
    losses, errors = figure.subplots(1, 2)
    losses.set_label("loss")
    errors.set_label("error")
    losses.plot(epochs, [r.val_loss for r in history], color=style.OTHER_COLOUR, ls="-", lw=1.6, label="validation")
    losses.plot(epochs, [r.train_loss for r in history], color=style.OTHER_COLOUR, ls="--", lw=1.2, label="training")
    values = [v for r in history for v in (r.train_loss, r.val_loss) if v > 0]
    if values and max(values) > 10 * min(values):  # a log scale only where the loss falls by a decade or more
        losses.set_yscale("log")
        style.plain_log_ticks(losses)
    style.axis_label(losses, "loss (mm², the paper's)")
    agents = len(history[0].val_terminal_mae_mm) if history else 0
    for agent in range(1, agents + 1):
        errors.plot(epochs, [r.val_terminal_mae_mm[agent - 1] for r in history], color=style.agent_colour(agent),
                    ls="-", lw=1.6, label=style.series_label(agent, "validation"))
        errors.plot(epochs, [r.train_terminal_mae_mm[agent - 1] for r in history], color=style.agent_colour(agent),
                    ls="--", lw=1.2, label=style.series_label(agent, "training"))
    style.axis_label(errors, "terminal opening error, MAE (mm)")
    for ax in (losses, errors):
        ax.set_xlabel("epoch", fontsize=style.LABEL_FONT)
        style.whole_numbers(ax)
        style.grid(ax)
        ax.legend(fontsize=style.LEGEND_FONT, frameon=False)
    figure.suptitle(title, x=0.01, ha="left", fontsize=11)
    return figure
