"""One look for every gripkit figure: a colour per agent (the same in every panel and every figure), a line style
per kind of series, agents named in legends, units on axes, whole-number epochs, and panels drawn only when they
hold something (what was left out is said in a note at the foot of the figure, so nothing disappears silently).

Pure helpers on matplotlib objects handed in; matplotlib itself is imported by `gripkit.figures.output`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

AGENT_COLOURS = {1: "#1f77b4", 2: "#d95f02"}
"""Agent 1 blue, agent 2 orange: distinct for the common colour-blindnesses and in greyscale print."""
OTHER_COLOUR = "0.25"
"""Anything that is not one agent's (a loss, a threshold)."""
LINE_STYLES = {"measured": "-", "target": "--", "command": "--", "predicted": ":", "on rig": "-."}
"""The kind of a series, the same in every figure: what was measured is solid."""
LINE_WIDTHS = {"measured": 1.6, "target": 1.1, "command": 1.1, "predicted": 1.3, "on rig": 1.1}
PHASE_COLOURS = {"start": "0.85", "approach": "#bcbd22", "grasp": "#2ca02c", "hold": "#9467bd"}
LEGEND_FONT = 7.5
LABEL_FONT = 9


def agent_colour(agent: int) -> str:
    return AGENT_COLOURS.get(agent, OTHER_COLOUR)


def agent_name(agent: int) -> str:
    return f"agent {agent}"


def series_label(agent: int, kind: str) -> str:
    """A line's legend entry: "agent 1 opening", "agent 2 predicted"."""
    return f"{agent_name(agent)} {kind}"


def plot_agent(ax: Axes, x: np.ndarray, y: np.ndarray, agent: int, kind: str, *, label: str | None = None) -> None:
    """One agent's series in its colour, the style of its kind ("measured", "target", "predicted", ...)."""
    ax.plot(x, y, color=agent_colour(agent), ls=LINE_STYLES.get(kind, "-"), lw=LINE_WIDTHS.get(kind, 1.2),
            label=label or series_label(agent, kind))


def has_values(values: np.ndarray | None) -> bool:
    """Whether a series says anything: some finite value that is not zero (a current of 0 mA throughout is a
    rig that does not report current, not a measurement worth a panel)."""
    if values is None:
        return False
    array = np.asarray(values, dtype=float)
    finite = array[np.isfinite(array)]
    return bool(finite.size) and bool(np.any(finite != 0))


def why_left_out(values: np.ndarray | None, unit: str) -> str:
    """"not recorded" or "0 mA throughout": said at the foot of a figure for a panel not drawn."""
    if values is None:
        return "not recorded"
    array = np.asarray(values, dtype=float)
    return f"0 {unit} throughout" if np.isfinite(array).any() else "not recorded"


def axis_label(ax: Axes, text: str) -> None:
    """A y label with its unit, e.g. "velocity (mm/s)"."""
    ax.set_ylabel(text, fontsize=LABEL_FONT)


def grid(ax: Axes) -> None:
    ax.grid(True, color="0.9", lw=0.8)
    ax.tick_params(labelsize=8)


def legend_beside(ax: Axes, *, title: str | None = None) -> None:
    """The legend to the right of the axes, outside the data, in the order the lines were drawn."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=LEGEND_FONT,
                  frameon=False, title=title, title_fontsize=LEGEND_FONT)


def whole_numbers(ax: Axes) -> None:
    """Ticks on whole numbers only (epochs, runs): never "epoch 1.25"."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def plain_log_ticks(ax: Axes) -> None:
    """A log-scale y axis labelled 1, 2, 5, 10, 20 rather than 10^1 and 1.7 × 10^1; the ticks between stay
    unlabelled so that the labels never crowd."""
    import math

    from matplotlib.ticker import FuncFormatter

    def label(value: float, _: object) -> str:
        if value <= 0:
            return ""
        mantissa = round(value / 10 ** math.floor(math.log10(value)), 6)
        return f"{value:g}" if mantissa in (1.0, 2.0, 5.0) else ""

    ax.yaxis.set_major_formatter(FuncFormatter(label))
    ax.yaxis.set_minor_formatter(FuncFormatter(label))


def not_drawn(figure: Figure, panels: Sequence[str]) -> None:
    """Name the panels left out and why ("current: 0 mA throughout"), in small grey type at the foot."""
    if panels:
        figure.supxlabel("not drawn: " + "; ".join(panels), fontsize=7, color="0.4", x=0.01, ha="left")


def event_groups(events: Sequence[tuple[float, str]], span_s: float, *, share: float = 0.03) -> list[
        tuple[float, list[str]]]:
    """Events closer than `share` of the time span to the previous one as one group (one numbered mark), so
    their labels never print over each other: [(time of the first, [texts])]."""
    groups: list[tuple[float, list[str]]] = []
    gap = max(span_s, 1e-9) * share
    for t, text in sorted(events, key=lambda e: e[0]):
        if groups and t - groups[-1][0] <= gap:
            groups[-1][1].append(text)
        else:
            groups.append((t, [text]))
    return groups


def mark_events(axes: Sequence[Axes], groups: Sequence[tuple[float, list[str]]]) -> list[str]:
    """A dotted line on every panel and a small number above the top one for each group; returns the key
    ("event 1 at 0.28 s: first contact (agents 1, 2); approach done"), which the caller puts in a legend or note."""
    key = []
    for number, (t, texts) in enumerate(groups, start=1):
        for ax in axes:
            ax.axvline(t, color="0.35", lw=0.8, ls=":")
        axes[0].annotate(str(number), (t, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 2),
                         textcoords="offset points", ha="center", va="bottom", fontsize=7,
                         bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": "0.35", "lw": 0.6})
        key.append(f"event {number} at {t:.2f} s: {'; '.join(texts)}")
    return key
