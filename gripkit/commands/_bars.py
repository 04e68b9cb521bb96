"""gripkit's progress bars: on a terminal's stderr only, with elapsed time and ETA."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from ..console import live_display, stderr_console

Counter = Callable[[int, int], None]
"""(done, total): called as the work goes."""


def bar_progress(*extra: Any, transient: bool = False) -> Any:  # noqa: ANN401 - rich.progress.Progress, lazily
    """A rich `Progress` on stderr with gripkit's columns (description, bar, n of N, elapsed, ETA) and `extra`."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn(), *extra, console=stderr_console(), transient=transient)


@contextmanager
def counting_bar(label: str, *, quiet: bool = False) -> Iterator[Counter | None]:
    """A transient bar while the block runs; None (no bar) off a terminal or when quiet (`--json`), so a
    redirected stderr gets no control codes."""
    if not live_display(quiet):
        yield None
        return
    with bar_progress(transient=True) as bar:
        task = bar.add_task(label, total=None)
        yield lambda done, total: bar.update(task, completed=done, total=total)
