"""A stop request (Ctrl-C, SIGTERM, SIGHUP) that cannot be lost on the way to the command that must stop.

Python runs a signal handler between two bytecodes of the main thread. When those happen to belong to a
weakref callback or a `__del__` (h5py closes its objects through one), the `KeyboardInterrupt` the handler
raises is printed as "Exception ignored in: …" and dropped, and the command runs to its end and exits 0.
So the handler also records the signal: long loops call `check_stop()` at safe points, the command's signal
scope re-raises on its way out, and inside `deferred_stop()` the handler only records, so nothing is raised
inside a library's internals at all. Library code calls these freely: outside a signal scope nothing is ever
recorded and `check_stop()` costs one attribute read.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


class StopRequested(KeyboardInterrupt):
    """A stop signal, raised where Ctrl-C's `KeyboardInterrupt` would be (everything that stops on Ctrl-C stops on
    it), and saying which signal it was, so that a stop line names it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def stop_cause(exc: BaseException | None = None) -> str:
    """How a stop line says what stopped a command: "stopped by the user (Ctrl-C)" for SIGINT (or a plain
    `KeyboardInterrupt`), "stopped by SIGTERM", "stopped by SIGHUP (the terminal closed)"."""
    signum = getattr(exc, "signum", signal.SIGINT)
    if signum == signal.SIGINT:
        return "stopped by the user (Ctrl-C)"
    if signum == signal.SIGHUP:
        return "stopped by SIGHUP (the terminal closed)"
    return f"stopped by {signal.Signals(signum).name}"


class _State:
    signum: int | None = None
    deferred: int = 0
    scopes: int = 0
    parent_stops: bool = False
    early: int | None = None


_state = _State()


def request_stop(signum: int) -> None:
    """What a stop signal's handler does: remember it, and raise at once unless a deferred block runs."""
    if _state.signum is None:
        _state.signum = signum
    if not _state.deferred:
        raise StopRequested(signum)


def stop_requested() -> int | None:
    """The first stop signal received in the current scope, or None."""
    return _state.signum


def check_stop() -> None:
    """Raise `KeyboardInterrupt` if a stop was requested (a safe point of a long loop)."""
    if _state.signum is not None:
        raise StopRequested(_state.signum)


def clear_stop() -> None:
    """Forget a recorded stop (a new signal scope starts)."""
    _state.signum = None


@contextmanager
def deferred_stop() -> Iterator[None]:
    """While the block runs a stop signal is only recorded; the block calls `check_stop()` where it may stop,
    and a stop that came is raised as the block ends."""
    _state.deferred += 1
    try:
        yield
    finally:
        _state.deferred -= 1
    check_stop()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Ctrl-C (SIGINT); kill or a job scheduler (SIGTERM); a closed terminal or a dropped ssh session (SIGHUP)."""


@contextmanager
def stop_signals_as_interrupt() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise `StopRequested` (a KeyboardInterrupt), which every
    command turns into the rig's safe state (or its clean-up) and exit 130; the previous handlers come back
    afterwards.

    The signal is also recorded (`gripkit.interrupts`): a KeyboardInterrupt swallowed on its way (raised inside
    a weakref callback, printed as "Exception ignored") is raised again as the block ends, so the first Ctrl-C
    always stops the command. A signal that was ignored when gripkit started (`nohup`, a background job of a
    non-interactive shell) stays ignored. Scopes nest (a command's around an activity's): only the outermost
    starts and ends with no stop recorded. In a worker process whose parent stops it
    (`leave_stop_signals_to_the_parent`), or outside the main thread (Python runs signal handlers there only, and
    refuses to install one elsewhere: an activity a library caller runs in a thread), the scope changes nothing."""
    if _state.parent_stops or threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        request_stop(signum)

    if not _state.scopes:
        clear_stop()
    _state.scopes += 1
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
        _state.scopes -= 1
        if not _state.scopes:
            clear_stop()


def record_stop_signals_early() -> None:
    """For the program's entry point, before the CLI's imports: a stop signal that comes while gripkit starts is
    only recorded (`raise_early_stop` raises it once the CLI can say so in one line), where Python's default
    would end it with no line at all (SIGTERM, SIGHUP) or a traceback (Ctrl-C)."""
    def handler(signum: int, frame: FrameType | None) -> None:
        if _state.early is None:
            _state.early = signum

    for signum in STOP_SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, handler)


def raise_early_stop() -> None:
    """Raise the stop signal `record_stop_signals_early` recorded, if one came (call inside a signal scope)."""
    signum, _state.early = _state.early, None
    if signum is not None:
        raise StopRequested(signum)


def leave_stop_signals_to_the_parent() -> None:
    """For a worker process: its parent handles Ctrl-C and ends it (SIGTERM) when told to stop, so no scope in
    this process turns a stop signal into an exception of its own."""
    _state.parent_stops = True
