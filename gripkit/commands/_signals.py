"""Stop signals end a command the way Ctrl-C does: safe state, data kept, one line."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager

from ..interrupts import check_stop, clear_stop, request_stop

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Ctrl-C (SIGINT); kill or a job scheduler (SIGTERM); a closed terminal or a dropped ssh session (SIGHUP)."""


@contextmanager
def stop_signals_as_interrupt() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt, which every command turns into
    the rig's safe state (or its clean-up) and exit 130; the previous handlers come back afterwards.

    The signal is also recorded (`gripkit.interrupts`): a KeyboardInterrupt swallowed on its way (raised inside
    a weakref callback, printed as "Exception ignored") is raised again as the block ends, so the first Ctrl-C
    always stops the command. A signal that was ignored when gripkit started (`nohup`, a background job of a
    non-interactive shell) stays ignored."""

    def handler(signum, frame):  # noqa: ARG001
        request_stop(signum)

    clear_stop()
    previous = {}
    for signum in STOP_SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield
        check_stop()
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
        clear_stop()
