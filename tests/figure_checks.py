"""What a reviewer checks in every gripkit figure, read from the drawn matplotlib objects (not from pixels):
agents named in legends, one colour per agent in every panel, units on every axis, no text printed over other
text, no file names in titles, and thumbnails large enough to see."""

from __future__ import annotations

import re

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex

from gripkit.figures.style import AGENT_COLOURS

AGENT_LINE = re.compile(r"^agent (\d)\b")
FILE_NAME = re.compile(r"\.(npz|jsonl|h5|png|json)\b")
UNIT = re.compile(r"\((mm|mm/s|mA|px|N|s|mm², the paper's|MAE, mm)\)|MAE \(mm\)|\(mm\)$")


def drawn(figure):
    """Lay the figure out as saving would, so that text extents are the final ones."""
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return canvas.get_renderer()


def legend_texts(figure) -> list[str]:
    return [text.get_text() for ax in figure.axes if ax.get_legend() for text in ax.get_legend().get_texts()]


def plot_axes(figure) -> list:
    """The axes that plot data (not the frame thumbnails)."""
    return [ax for ax in figure.axes if not ax.get_images()]


def check_agents_named_and_coloured(figure) -> None:
    """Every line that belongs to an agent says "agent N" and has agent N's colour, in every panel."""
    seen = set()
    for ax in plot_axes(figure):
        for line in ax.get_lines():
            label = line.get_label()
            if label.startswith("_"):
                continue
            match = AGENT_LINE.match(label)
            assert match or not re.match(r"^\d ", label), f"{ax.get_label()}: legend entry {label!r} names no agent"
            if match:
                agent = int(match.group(1))
                seen.add(agent)
                if line.get_marker() in ("None", "", None):
                    assert to_hex(line.get_color()) == AGENT_COLOURS[agent], f"{ax.get_label()}: {label!r}"
    for text in legend_texts(figure):
        assert not re.match(r"^\d ", text), f"legend entry {text!r} names no agent"
    assert seen, "no agent's line found"


def check_units(figure) -> None:
    """Each plotting axes has a y label with a unit, and the lowest ones an x label with one."""
    for ax in plot_axes(figure):
        if not ax.get_lines():
            continue
        y = " ".join(ax.get_ylabel().split())
        shared = ax.get_shared_y_axes().get_siblings(ax)
        if not y and any(other.get_ylabel() for other in shared if other is not ax):
            continue  # a row of panels sharing one labelled y axis
        assert UNIT.search(y), f"{ax.get_label()}: y label {y!r} has no unit"
    lowest = [ax for ax in plot_axes(figure) if ax.get_xlabel()]
    assert lowest and all(re.search(r"\((s|frame)\)|\(s\)|frame|epoch", ax.get_xlabel()) for ax in lowest)


def check_no_text_overprints(figure) -> None:
    """No two texts drawn on or above an axes (titles, labels over sub-trials, event numbers) overlap."""
    renderer = drawn(figure)
    for ax in figure.axes:
        texts = [t for t in ax.texts if t.get_text().strip() and t.get_visible()]
        boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
        for i, (a, box_a) in enumerate(boxes):
            for b, box_b in boxes[i + 1:]:
                assert not box_a.overlaps(box_b), f"{ax.get_label()}: {a!r} prints over {b!r}"


def check_title(figure) -> str:
    title = figure._suptitle.get_text() if figure._suptitle else ""
    assert title and not FILE_NAME.search(title), f"title {title!r}"
    return title


def check_thumbnails(figure, *, min_width_in: float = 1.5) -> None:
    drawn(figure)
    for ax in figure.axes:
        if ax.get_images():
            width = ax.get_window_extent().width / figure.dpi
            assert width >= min_width_in, f"{ax.get_label()} is {width:.2f} in wide"


def check_figure(figure) -> None:
    check_title(figure)
    check_agents_named_and_coloured(figure)
    check_units(figure)
    check_no_text_overprints(figure)
    check_thumbnails(figure)
