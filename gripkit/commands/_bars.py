"""gripkit's progress bars: on a terminal's stderr only, with elapsed time and ETA."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from gripkit.console import live_display, stderr_console

Counter = Callable[[int, int], None]
"""(done, total): called as the work goes."""


DESCRIPTION_MAX = 24
"""Characters of a bar's description at most ("  trial_001 sub-trial 1"): with the counts and times beside it,
the bar keeps about 30 of 80 columns."""


def bar_progress(*, transient: bool = False) -> Any:
    """A rich `Progress` on stderr with gripkit's columns (description, bar, n of N, elapsed, ETA), and a status
    line under the bars (`progress.status = "..."`). Anything that changes per frame goes on that line, never in
    a column: a wide column squeezed the bars to four characters on an 80-column terminal."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.table import Column
    from rich.text import Text

    class StatusProgress(Progress):
        status = ""

        def get_renderables(self):  # noqa: ANN202 - rich's renderables
            yield self.make_tasks_table(self.tasks)
            if self.status:
                yield Text(self.status, no_wrap=True, overflow="ellipsis")

    description = TextColumn("{task.description}", table_column=Column(no_wrap=True, overflow="ellipsis",
                                                                       max_width=DESCRIPTION_MAX))
    return StatusProgress(description, BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                          console=stderr_console(), transient=transient)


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
