"""What `gripkit train` shows while it runs: a live display on a terminal (rich), and plain progress lines
through gripkit's logger for everything else (nohup, an ssh log, `--log-file`).

Without a terminal a line is shown at most every `EVERY_S` seconds and at every epoch that improves the
validation error (epoch, train and validation loss, error, elapsed, ETA); the others go out at INFO, so `-v`
shows every epoch and `--log-file` keeps them all. On a terminal the live display replaces the NOTE lines.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from gripkit.console import NOTE, stderr_console

EVERY_S = 30.0
log = logging.getLogger("gripkit.train")


def duration(seconds: float) -> str:
    """3h05m, 12m04s, 42s."""
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


class TrainProgress:
    """Receives the trainer's progress events; `clock` is injected (tests)."""

    def __init__(self, *, live: bool, early_stop: int, clock: Callable[[], float] = time.monotonic) -> None:
        self.live = live
        self.early_stop = early_stop
        self._clock = clock
        self._last_shown = clock()
        self._display = _Display() if live else None
        self._session_epochs = 0
        self._session_seconds = 0.0

    def __enter__(self) -> TrainProgress:
        if self._display is not None:
            self._display.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._display is not None:
            self._display.stop()

    def update(self, event: str, fields: dict[str, Any]) -> None:
        if self._display is not None:
            self._display.update(event, fields)
        if event == "prepare":
            self._prepare(fields)
        elif event == "epoch":
            self._epoch(fields)

    def _due(self, now: float) -> bool:
        return now - self._last_shown >= EVERY_S

    def _emit(self, shown: bool, message: str) -> None:
        level = NOTE if shown and not self.live else logging.INFO
        if level == NOTE:
            self._last_shown = self._clock()
        log.log(level, message)

    def _prepare(self, fields: dict[str, Any]) -> None:
        done, total = fields["done"], fields["total"]
        if self._due(self._clock()) or done == total:
            self._emit(self._due(self._clock()), f"loading frames: {done} of {total} sub-trials")

    def _epoch(self, fields: dict[str, Any]) -> None:
        record, epochs = fields["record"], fields["epochs"]
        self._session_epochs += 1
        self._session_seconds += record.seconds
        per_epoch = self._session_seconds / self._session_epochs
        left = per_epoch * (epochs - record.epoch)
        eta = f"ETA {'≤' if self.early_stop else ''}{duration(left)}"
        mark = " (best)" if record.best else ""
        message = (
            f"epoch {record.epoch}/{epochs}: train loss {record.train_loss:.4g}, val loss {record.val_loss:.4g}, "
            f"error {record.val_error_mm:.3f} mm{mark}, elapsed {duration(fields['elapsed_s'])}, {eta}"
        )
        self._emit(record.best or self._due(self._clock()), message)


class _Display:
    """Epoch, batch, losses and ETA on stderr while it is a terminal (rich)."""

    def __init__(self) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("{task.description:<10}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"), console=stderr_console(), transient=True,
        )
        self._tasks: dict[str, Any] = {}

    def start(self) -> None:
        self._progress.start()

    def stop(self) -> None:
        self._progress.stop()

    def _task(self, name: str, total: int) -> Any:
        if name not in self._tasks:
            self._tasks[name] = self._progress.add_task(name, total=total, info="")
        return self._tasks[name]

    def update(self, event: str, fields: dict[str, Any]) -> None:
        if event == "prepare":
            self._progress.update(self._task("loading", fields["total"]), completed=fields["done"])
        elif event == "batch":
            task = self._task("batch", fields["batches"])
            self._progress.update(task, total=fields["batches"], completed=fields["batch"],
                                  info=f"loss {fields['loss']:.4g}")
        elif event == "epoch":
            record = fields["record"]
            self._progress.update(
                self._task("epochs", fields["epochs"]), completed=record.epoch,
                info=f"train {record.train_loss:.4g}  val {record.val_loss:.4g}  error {record.val_error_mm:.3f} mm"
                     f"  (best {fields['best_error_mm']:.3f} at epoch {fields['best_epoch']})",
            )
