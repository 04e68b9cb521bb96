"""Opening traces of both grippers per object and controller (the paper's Fig. 4), drawn by
`gripkit.figures.traces` in gripkit's one figure style."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from gripkit.errors import DataError, UsageError
from gripkit.evaluate.runs import RunResult


def write_traces(
    results: Sequence[RunResult], objects: Sequence[str], controllers: Sequence[str], path: Path
) -> None:
    """For each object and controller its first run with a trace; written atomically (a file that cannot be
    written is a DataError: the evaluation itself has finished)."""
    from gripkit.figures import save_figure
    from gripkit.figures.traces import TracePanel, traces_figure

    panels = []
    for obj in objects:
        for controller in controllers:
            run = next((r for r in results if r.spec.object_name == obj and r.spec.controller == controller
                        and r.trace.time_s), None)
            if run is not None:
                trace = run.trace
                panels.append(TracePanel(obj, controller, f"run {run.spec.index}: {run.outcome.value}", trace.time_s,
                                         (trace.opening_1_mm, trace.opening_2_mm), trace.handover_s))
    try:
        save_figure(traces_figure(panels, objects, controllers), path, dpi=110)
    except UsageError as exc:
        raise DataError(str(exc)) from None
