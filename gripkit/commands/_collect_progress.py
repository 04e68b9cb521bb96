"""What `collect` shows while it records and what it reports after: bars on stderr, the summary on stdout.

On a terminal: one overall bar (trial k of N, elapsed, ETA over every pair to record) and a transient bar for
the sub-trial in flight. Elsewhere (`collect 2> log`, CI): one plain line per trial. The summary is read back
from the dataset as written, so it reports what is on disk, not what the runner meant to write.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from gripkit.commands._bars import bar_progress
from gripkit.console import live_display, printable_line, quiet_asked


class CollectProgress:
    """The runner's progress callback; also remembers which trial each warning was logged during."""

    def __init__(self, *, trials: int, sub_trials: int, pairs_per_sub_trial: int, quiet: bool) -> None:
        self.pairs_per_trial = sub_trials * pairs_per_sub_trial
        self.total_pairs = trials * self.pairs_per_trial
        self.trials = trials
        self.live = live_display(quiet)
        self.quiet = quiet or quiet_asked()
        self.warnings: dict[str, list[str]] = {}
        self._trial: str | None = None
        self._trial_index = 0
        self._sub: tuple[str, int] | None = None
        self._done_pairs = 0
        self._progress: Any = None
        self._overall: Any = None
        self._task: Any = None
        self._catcher = _WarningCatcher(self)

    def __enter__(self) -> CollectProgress:
        logging.getLogger("gripkit").addHandler(self._catcher)
        if self.live:
            self._progress = bar_progress()
            self._progress.start()
            self._overall = self._progress.add_task(f"trial 1 of {self.trials}", total=self.total_pairs)
        return self

    def update(self, p) -> None:  # noqa: ANN001 - gripkit.collect.runner.FrameProgress
        if p.trial != self._trial:
            self._trial = p.trial
            self._trial_index += 1
            if not self.live and not self.quiet:
                sys.stderr.write(f"recording {p.trial} ({self._trial_index} of {self.trials})\n")
        sub = (p.trial, p.sub_trial)
        if sub != self._sub:
            self._sub = sub
            if self._task is not None:
                self._progress.remove_task(self._task)  # transient: only the sub-trial in flight shows
                self._task = None
        self._done_pairs += 1
        if self._progress is None:
            return
        self._progress.status = (f"  agent {p.active_agent} active   openings {p.openings_mm[0]:.2f} / "
                                 f"{p.openings_mm[1]:.2f} mm   {p.rate_hz:4.1f} pairs/s   lost {p.dropped_frames}")
        if self._task is None:
            self._task = self._progress.add_task(f"  {p.trial} sub-trial {p.sub_trial}", total=p.frames_per_sub_trial)
        self._progress.update(self._task, completed=p.frame + 1)
        self._progress.update(self._overall, completed=self._done_pairs,
                              description=f"trial {self._trial_index} of {self.trials}")

    def one_more_trial(self) -> None:
        """A trial was discarded or is recorded again: the session records one more than it planned."""
        self.trials += 1
        self.total_pairs += self.pairs_per_trial
        if self._progress is not None:
            self._progress.update(self._overall, total=self.total_pairs)

    @contextmanager
    def paused(self) -> Iterator[None]:
        """The bars off the screen while the operator is asked something, back afterwards."""
        if self._progress is None:
            yield
            return
        self._progress.stop()
        try:
            yield
        finally:
            self._progress.start()

    def __exit__(self, *exc: object) -> None:
        logging.getLogger("gripkit").removeHandler(self._catcher)
        if self._progress is not None:
            self._progress.stop()


class _WarningCatcher(logging.Handler):
    """Files each warning under the trial being recorded, for the summary (it still prints as usual)."""

    def __init__(self, progress: CollectProgress) -> None:
        super().__init__(logging.WARNING)
        self.progress = progress

    def emit(self, record: logging.LogRecord) -> None:
        trial = self.progress._trial or "(before the first trial)"
        self.progress.warnings.setdefault(trial, []).append(" ".join(record.getMessage().split()))


@dataclass(frozen=True)
class TrialSummary:
    """One recorded trial as read back from the dataset."""

    name: str
    status: str
    initial_width_mm: float
    slip_opening_mm: float
    sub_trials_complete: int
    sub_trials: int
    pairs: int
    labels_mm: tuple[float | None, ...]
    """Each sub-trial's label S (mm; None: interrupted, or the `empty` material)."""
    first_slip_frames: tuple[int | None, ...]
    """Each sub-trial's first frame with the active gripper slipping (None: no slip flagged)."""
    duration_s: float | None
    warnings: tuple[str, ...] = field(default=())
    note: str | None = None
    """The operator's note (trial.json), if any."""

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "status": self.status, "initial_width_mm": self.initial_width_mm,
            "slip_opening_mm": self.slip_opening_mm, "sub_trials_complete": self.sub_trials_complete,
            "sub_trials": self.sub_trials, "pairs": self.pairs, "labels_mm": list(self.labels_mm),
            "first_slip_frames": list(self.first_slip_frames), "duration_s": self.duration_s,
            "warnings": list(self.warnings),
            "note": self.note,
        }


def summarise(dataset_root, names: list[str], warnings: dict[str, list[str]]) -> list[TrialSummary]:  # noqa: ANN001
    from gripkit.dataset import SubTrialStatus
    from gripkit.dataset.opening import open_dataset

    dataset = open_dataset(dataset_root)
    summaries = []
    for name in names:
        trial = dataset.trial(name)
        subs = trial.sub_trials()
        meta = trial.meta
        summaries.append(TrialSummary(
            name=name,
            status=trial.status,
            initial_width_mm=float(meta["initial_width_mm"]),
            slip_opening_mm=float(meta["slip_opening_mm"]),
            sub_trials_complete=sum(s.status == SubTrialStatus.COMPLETE for s in subs),
            sub_trials=len(subs),
            pairs=sum(len(s.frames) for s in subs),
            labels_mm=tuple(s.measured_slip_opening_mm for s in subs),
            first_slip_frames=tuple(_first_slip(s) for s in subs),
            duration_s=_duration_s(subs),
            warnings=tuple(warnings.get(name, ())),
            note=meta.get("note") if isinstance(meta.get("note"), str) else None,
        ))
    return summaries


def _first_slip(sub) -> int | None:  # noqa: ANN001 - SubTrial
    agent = sub.active_agent
    if not isinstance(agent, int) or not 1 <= agent <= sub.agents:
        return None
    return next((f.index for f in sub.frames if f.slip[agent - 1]), None)


def _duration_s(subs) -> float | None:  # noqa: ANN001 - list[SubTrial]
    """From the first recorded pair to the last, on the sensors' clock."""
    stamps = [t for s in subs for f in s.frames for t in f.sensor_timestamps_s]
    return (max(stamps) - min(stamps)) if stamps else None


def print_summary(summaries: list[TrialSummary], dataset_root, seed: int) -> None:  # noqa: ANN001
    """The summary table on stdout, within 80 columns; plain text (no control codes) when stdout is a file.
    S: the sub-trials' measured slippage openings (the labels), one value when they agree."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{len(summaries)} trial(s) in {dataset_root} (seed {seed})", title_justify="left")
    for column in ("trial", "status", "widths mm", "S mm", "slip frame", "s", "warn"):
        table.add_column(column, justify="left" if column in ("trial", "status") else "right")
    for s in summaries:
        labels = [v for v in s.labels_mm if v is not None]
        label = "-" if not labels else (f"{min(labels):.2f}" if max(labels) - min(labels) < 0.005
                                        else f"{min(labels):.2f}-{max(labels):.2f}")
        slips = " ".join("-" if v is None else str(v) for v in s.first_slip_frames)
        table.add_row(s.name, f"{s.status} {s.sub_trials_complete}/{s.sub_trials}",
                      f"{s.initial_width_mm:.2f}/{s.slip_opening_mm:.2f}", label, slips,
                      "-" if s.duration_s is None else f"{s.duration_s:.0f}", str(len(s.warnings)))
    console = Console()
    console.print(table)
    for s in summaries:
        if s.note:
            console.print(f"{s.name}: note: {printable_line(s.note)}", markup=False, highlight=False)
        for line in s.warnings:
            console.print(f"{s.name}: warning: {line}", markup=False, highlight=False)
