"""A counting progress bar on a terminal's stderr, for the dataset commands that read every image."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from ..console import live_display, stderr_console

Counter = Callable[[int, int], None]
"""(done, total): called as the work goes."""


@contextmanager
def counting_bar(label: str, *, quiet: bool = False) -> Iterator[Counter | None]:
    """A transient bar with elapsed time and ETA while the block runs; None (no bar) off a terminal or when
    quiet (`--json`), so a redirected stderr gets no control codes."""
    if not live_display(quiet):
        yield None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=stderr_console(), transient=True) as bar:
        task = bar.add_task(label, total=None)
        yield lambda done, total: bar.update(task, completed=done, total=total)
