"""The evaluation's table: successes per object and controller beside the paper's Table III, and why runs failed."""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Sequence
from typing import Any

from gripkit.control.defaults import ControllerKind
from gripkit.evaluate.runs import RunResult

PAPER_TRIALS = 10
_TWO, _SINGLE, _PD = ControllerKind.TWO_AGENT, ControllerKind.SINGLE, ControllerKind.PD
PAPER_SUCCESSES = {
    # /work/shared/reference/controller.md, Table III: successes in 10 real trials (no model-based MPC there)
    "banana": {_TWO: 10, _SINGLE: 9, _PD: 7},
    "pepperoni_stick": {_TWO: 10, _SINGLE: 7, _PD: 6},
    "pringles_can": {_TWO: 10, _SINGLE: 8, _PD: 5},
    "pvc_pipe": {_TWO: 10, _SINGLE: 10, _PD: 6},
    "coffee_bean_bag": {_TWO: 9, _SINGLE: 7, _PD: 6},
}
LEGEND = ("x/N: successes in N simulated runs (a stable grasp held for the hold time without drop, damage or slip, "
          "judged by the simulated world); (k/10): the paper's successes in 10 real trials, its Table III (the "
          "paper has no model-based MPC).")
HEADINGS = {_TWO: "two-agent MPC", _SINGLE: "single-agent MPC", _PD: "PD (contact area)",
            ControllerKind.MODEL_MPC: "model-based MPC"}


class Summary:
    """The runs grouped by (object, controller), in the order asked for."""

    def __init__(self, results: Sequence[RunResult], objects: Sequence[str], controllers: Sequence[str]) -> None:
        self.objects, self.controllers = list(objects), list(controllers)
        self.cells: dict[tuple[str, str], list[RunResult]] = {(o, c): [] for o in objects for c in controllers}
        for result in results:
            self.cells.setdefault((result.spec.object_name, result.spec.controller), []).append(result)

    def cell_text(self, obj: str, controller: str, *, paper: bool = True) -> str:
        runs = self.cells[(obj, controller)]
        text = f"{sum(r.success for r in runs)}/{len(runs)}"
        real = PAPER_SUCCESSES.get(obj, {}).get(controller)
        return f"{text} ({real}/{PAPER_TRIALS})" if paper and real is not None else text

    def median_time_text(self, obj: str, controller: str) -> str:
        runs = self.cells[(obj, controller)]
        times = [r.time_to_stable_grasp_s for r in runs if r.time_to_stable_grasp_s is not None]
        if not times:
            return "—"
        reached = "" if len(times) == len(runs) else f" ({len(times)}/{len(runs)})"
        return f"{statistics.median(times):.2f}{reached}"

    def median_peak_force_n(self, obj: str, controller: str, *, held: bool = False) -> float | None:
        """The median of the runs' largest normal force (the world's); `held`: of the successful runs only."""
        forces = [r.peak_force_n for r in self.cells[(obj, controller)]
                  if r.peak_force_n is not None and (r.success or not held)]
        return statistics.median(forces) if forces else None

    def peak_force_text(self, obj: str, controller: str) -> str:
        value = self.median_peak_force_n(obj, controller, held=True)
        return "—" if value is None else f"{value:.1f}"

    def failures(self) -> list[tuple[str, str, str]]:
        """(object, controller, "3× dropped, 1× lost") for each cell with failed runs, most frequent first."""
        rows = []
        for (obj, controller), runs in self.cells.items():
            counts = Counter(r.outcome.value for r in runs if not r.success)
            if counts:
                rows.append((obj, controller, ", ".join(f"{n}× {what}" for what, n in counts.most_common())))
        return rows

    def to_json(self) -> list[dict[str, Any]]:
        cells = []
        for (obj, controller), runs in self.cells.items():
            times = [r.time_to_stable_grasp_s for r in runs if r.time_to_stable_grasp_s is not None]
            cells.append({
                "object": obj,
                "controller": controller,
                "runs": len(runs),
                "successes": sum(r.success for r in runs),
                "paper_successes": PAPER_SUCCESSES.get(obj, {}).get(controller),
                "paper_trials": PAPER_TRIALS,
                "median_time_to_stable_grasp_s": statistics.median(times) if times else None,
                "median_peak_force_n": self.median_peak_force_n(obj, controller),
                "median_peak_force_held_n": self.median_peak_force_n(obj, controller, held=True),
                "outcomes": dict(Counter(r.outcome.value for r in runs)),
            })
        return cells


def print_table(summary: Summary, title: str) -> None:
    """The table in the terminal (rich): successes (the paper's in brackets), then the failures' outcomes."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("object")
    for controller in summary.controllers:
        table.add_column(HEADINGS.get(controller, controller), justify="right")
    for obj in summary.objects:
        table.add_row(obj, *(summary.cell_text(obj, c) for c in summary.controllers))
    console = Console()
    console.print(table)
    console.print(LEGEND, highlight=False)
    failures = summary.failures()
    if failures:
        console.print("failed runs: " + "; ".join(f"{o} {c}: {what}" for o, c, what in failures), highlight=False)


def markdown(summary: Summary, settings_lines: Sequence[str]) -> str:
    """The table as markdown, with the median time to a stable grasp and the failures' outcomes."""
    heads = [HEADINGS.get(c, c) for c in summary.controllers]
    lines = ["## Table III on the simulated rig", "", *settings_lines, ""]
    lines += ["| object | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    lines += [f"| {o} | " + " | ".join(summary.cell_text(o, c) for c in summary.controllers) + " |"
              for o in summary.objects]
    lines += ["", LEGEND, "", "Median peak normal force of the successful runs (the world's, either gripper), N:", "",
              "| object | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    lines += [f"| {o} | " + " | ".join(summary.peak_force_text(o, c) for c in summary.controllers) + " |"
              for o in summary.objects]
    lines += ["", "Median time to a stable grasp (the world's, from the hand-over), s; in brackets how many runs "
              "reached one:", "", "| object | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    lines += [f"| {o} | " + " | ".join(summary.median_time_text(o, c) for c in summary.controllers) + " |"
              for o in summary.objects]
    failures = summary.failures()
    if failures:
        lines += ["", "Failed runs:", ""] + [f"- {o}, {c}: {what}" for o, c, what in failures]
    return "\n".join(lines) + "\n"
