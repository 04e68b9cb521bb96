"""The paper's Fig. 4: both grippers' openings over one run, one panel per object (row) and controller
(column), each agent in its own colour as in every gripkit figure, the hand-over to the controller marked."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gripkit.figures import style
from gripkit.figures.output import new_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class TracePanel:
    """One run's openings, as the evaluation measured them (s from the run's first tick, mm)."""

    object_name: str
    controller: str
    title: str
    """What the panel says of the run: "run 0: success"."""
    time_s: Sequence[float]
    openings_mm: tuple[Sequence[float], Sequence[float]]
    handover_s: float | None = None


def traces_figure(panels: Sequence[TracePanel], objects: Sequence[str], controllers: Sequence[str]) -> Figure:
    """A grid of objects × controllers; a cell without a finished run says so. Axes are labelled
    "OBJECT / CONTROLLER"."""
    figure = new_figure(max(6.0, 3.6 * len(controllers) + 1.6), 0.8 + 2.2 * len(objects))
    grid = figure.subplots(len(objects), len(controllers), squeeze=False, sharex=True, sharey="row")
    found = {(p.object_name, p.controller): p for p in panels}
    for row, obj in enumerate(objects):
        for column, controller in enumerate(controllers):
            ax: Axes = grid[row][column]
            ax.set_label(f"{obj} / {controller}")
            panel = found.get((obj, controller))
            if panel is None:
                ax.text(0.5, 0.5, "no finished run", transform=ax.transAxes, ha="center", va="center", color="0.5")
            else:
                _draw(ax, panel)
            ax.set_title(f"{obj} · {controller}" + (f" · {panel.title}" if panel else ""), fontsize=9)
            style.grid(ax)
            if column == 0:
                style.axis_label(ax, "opening (mm)")
            if row == len(objects) - 1:
                ax.set_xlabel("time since the run started (s)", fontsize=style.LABEL_FONT)
    style.legend_beside(grid[0][-1])
    figure.suptitle("Opening traces of both grippers per object and controller (first run of each)", x=0.01,
                    ha="left", fontsize=11)
    return figure


def _draw(ax: Axes, panel: TracePanel) -> None:
    for agent, openings in enumerate(panel.openings_mm, start=1):
        style.plot_agent(ax, panel.time_s, openings, agent, "measured", label=style.agent_name(agent))
    if panel.handover_s is not None and panel.time_s:
        at = min(range(len(panel.time_s)), key=lambda k: abs(panel.time_s[k] - panel.handover_s))
        for agent, openings in enumerate(panel.openings_mm, start=1):
            ax.plot([panel.time_s[at]], [openings[at]], "o", color=style.agent_colour(agent), ms=4,
                    mec="black", mew=0.6, label="hand-over to the controller" if agent == 1 else "_nolegend_")
