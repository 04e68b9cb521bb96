"""Both grippers' commands of a tick at once: agent 1's on the loop's thread, agent 2's on one worker thread.

Why threads, and only one: the two grippers sit on separate serial adapters (or TCP links), so their two FC23
exchanges (≈ 2.6 ms of wire time each at 115200 baud, more with the adapter's latency) can overlap; in series
they cost the sum, at once the longer of the two. An exchange is almost all waiting on a file descriptor, during
which the GIL is free, so a thread is enough; a process would add copies and start-up for nothing. The driver is
blocking (pymodbus's sync client, its own retries and link state) and already serialises its exchanges with a
lock; running it from a thread needs none of that to change, where an asyncio client would mean a second driver.
One worker, long-lived and owned by the loop, rather than a thread per tick: the hand-over is a queue put and a
future, tens of microseconds; the loop's thread does agent 1's exchange itself instead of idling.

A failure in either command is raised only once both have returned, so the safe state is never commanded while
the other exchange is still on its link; when both fail, the first in agent order is raised and its line names
the second too. Anything above (the watchdog, `rig.go_safe()`) sees one exception, as in series.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import TypeVar

from gripkit.closing import ClosedOnExit

T = TypeVar("T")


class BothGrippers(ClosedOnExit):
    """Runs one call per gripper, in parallel (the default) or in series (agent 1, then agent 2)."""

    def __init__(self, parallel: bool = True) -> None:
        self.parallel = parallel
        self._pool: ThreadPoolExecutor | None = None

    def run(self, calls: Sequence[Callable[[], T]]) -> list[T]:
        """Each call's result in agent order; a failure is raised once every call has returned."""
        if len(calls) != 2 or not self.parallel:
            return [call() for call in calls]  # in series a failure stops there, as before
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gripkit-agent2-command")
        second = self._pool.submit(calls[1])
        try:
            first = calls[0]()
        except BaseException as exc:
            wait([second])  # agent 2's exchange ends (bounded by its timeouts) before anyone goes safe
            other = second.exception()
            if other is not None:
                _mention(exc, other)
            raise
        return [first, second.result()]

    def close(self) -> None:
        """Stop the worker (after the call it is running, if any)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _mention(first: BaseException, second: BaseException) -> None:
    """Add the second failure to the first's one line (its type, hence its exit code, stays the first's)."""
    text = " ".join(str(second).split()) or type(second).__name__
    if first.args and isinstance(first.args[0], str):
        first.args = (f"{first.args[0]}; at the same time {text}", *first.args[1:])
    else:
        first.args = (f"{' '.join(str(first).split()) or type(first).__name__}; at the same time {text}",)
