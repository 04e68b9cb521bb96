"""The loss curves and the Fig. 4 traces in gripkit's one figure style: whole-number epochs, a log scale only
where the loss falls by a decade, one colour per agent (the trial and run figures' colours), agents named."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib", reason="the plot extra (matplotlib) is not installed")

from matplotlib.colors import to_hex

from gripkit.figures.loss import loss_figure
from gripkit.figures.style import AGENT_COLOURS, event_groups
from gripkit.figures.traces import TracePanel, traces_figure
from tests.figure_checks import check_figure, drawn, legend_texts


@dataclass
class Epoch:
    epoch: int
    train_loss: float
    val_loss: float
    train_terminal_mae_mm: list[float]
    val_terminal_mae_mm: list[float]


def history(epochs: int, first_loss: float, last_loss: float) -> list[Epoch]:
    losses = np.geomspace(first_loss, last_loss, epochs)
    return [Epoch(k + 1, float(v), float(v) * 0.8, [0.5 / (k + 1), 0.6 / (k + 1)], [0.4 / (k + 1), 0.5 / (k + 1)])
            for k, v in enumerate(losses)]


def axes_of(figure) -> dict:
    return {ax.get_label(): ax for ax in figure.axes}


def test_three_epochs_have_whole_number_ticks_and_a_linear_loss_axis() -> None:
    """Three epochs were ticked at 1.25, 1.5 ...; a loss that falls by less than a decade got 1.7 × 10^1."""
    figure = loss_figure(history(3, 17.0, 12.0), title="two-agent controller, small backbone")
    drawn(figure)
    for ax in figure.axes:
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks == [1, 2, 3], ticks
    assert axes_of(figure)["loss"].get_yscale() == "linear"
    check_figure(figure)
    assert legend_texts(figure) == ["validation", "training", "agent 1 validation", "agent 1 training",
                                    "agent 2 validation", "agent 2 training"]


def test_a_loss_falling_by_decades_is_drawn_on_a_log_axis_labelled_in_plain_numbers() -> None:
    figure = loss_figure(history(40, 20.0, 0.5), title="t")
    drawn(figure)
    loss = axes_of(figure)["loss"]
    assert loss.get_yscale() == "log"
    labels = [t.get_text() for t in loss.get_yticklabels(minor=True) + loss.get_yticklabels() if t.get_text()]
    assert labels and all("10^" not in t and "times" not in t and "×" not in t for t in labels), labels


def test_the_traces_are_objects_by_controllers_with_the_agents_colours(tmp_path: Path) -> None:
    t = [0.0, 0.1, 0.2, 0.3]
    panels = [TracePanel("banana", "two-agent", "run 0: success", t, ([40, 35, 33, 33], [40, 36, 33, 32]), 0.1),
              TracePanel("banana", "pd", "run 0: dropped", t, ([40, 35, 34, 34], [40, 36, 35, 35]), 0.1),
              TracePanel("pringles_can", "two-agent", "run 0: lost", t, ([79, 75, 75, 76], [79, 75, 75, 75]))]
    figure = traces_figure(panels, ["banana", "pringles_can"], ["two-agent", "pd"])
    axes = axes_of(figure)
    assert list(axes) == ["banana / two-agent", "banana / pd", "pringles_can / two-agent", "pringles_can / pd"]
    assert [t.get_text() for t in axes["pringles_can / pd"].texts] == ["no finished run"]
    for name in ("banana / two-agent", "banana / pd"):
        solid = [line for line in axes[name].get_lines() if line.get_marker() in ("None", "")]
        assert [to_hex(line.get_color()) for line in solid] == [AGENT_COLOURS[1], AGENT_COLOURS[2]]
        np.testing.assert_allclose(solid[0].get_ydata(), next(p for p in panels if name.endswith(p.controller)
                                                              and p.object_name == "banana").openings_mm[0])
    assert axes["banana / two-agent"].get_title() == "banana · two-agent · run 0: success"
    assert legend_texts(figure) == ["agent 1", "agent 2", "hand-over to the controller"]
    check_figure(figure)


def test_events_closer_than_a_share_of_the_span_are_one_group() -> None:
    events = [(0.30, "stable grasp"), (0.28, "first contact 1"), (0.29, "first contact 2"), (5.0, "end")]
    assert event_groups(events, 10.0) == [(0.28, ["first contact 1", "first contact 2", "stable grasp"]),
                                          (5.0, ["end"])]
    assert event_groups(events, 0.5) == [(0.28, ["first contact 1", "first contact 2"]), (0.30, ["stable grasp"]),
                                         (5.0, ["end"])]
