"""One way every activity that moves the grippers ends badly: in the rig's safe state, with one kind of error.

The closed loop, collection and replay each run inside `guarded(rig, ...)`, and a gripper driven by hand
(`gripkit gripper move`) inside `guarded(SingleGripper(gripper), ...)`: stop signals (Ctrl-C, SIGTERM, SIGHUP)
stop the block as Ctrl-C does, and whatever ends it early (a fault, a stop request) first puts the grippers in
the safe state (a single gripper: stopped where it stands) and then leaves as one `ActivityStopped` whose line
says what stopped where, why (naming the signal), and whether the grippers reached the safe state. It keeps the
cause's exit code (130 for every stop signal). Any other exception (a bug) leaves as it is, after the safe
state and `on_stop`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from gripkit.drivers.base import Rig, SingleGripper
from gripkit.errors import GripkitError, Interrupted, one_line
from gripkit.interrupts import stop_cause, stop_signals_as_interrupt

Guarded = Rig | SingleGripper
"""What an activity moves: a rig's two grippers, or one gripper driven by hand."""

log = logging.getLogger(__name__)


class ActivityStopped(GripkitError):
    """An activity on the rig ended early; the grippers were sent to the safe state (the line says if not)."""

    grippers_sent_safe = False
    """Set by the guard that raised it, so an outer guard passes it on instead of stopping the grippers again
    (an `ActivityStopped` raised inside an activity, such as the loop's watchdog, is a cause like any other)."""

    def __init__(self, message: str, *, cause: BaseException | None = None) -> None:
        super().__init__(message)
        self.cause = cause
        if isinstance(cause, GripkitError):
            self.exit_code = cause.exit_code
            self.settings = cause.settings


class ActivityInterrupted(ActivityStopped, Interrupted):
    """Stopped by the user or a stop signal."""

    exit_code = Interrupted.exit_code


@contextmanager
def guarded(
    rig: Guarded,
    activity: str,
    *,
    where: Callable[[], str] = lambda: "",
    on_stop: Callable[[str], None] | None = None,
    error: Callable[..., ActivityStopped] = ActivityStopped,
    safe_at_end: bool = False,
    note: str = "",
    note_settings: tuple[str, ...] = (),
) -> Iterator[None]:
    """Run the block as `activity` on `rig`. `where()` names the point reached (a tick, a frame) for the stop
    line, `on_stop(line)` records it (a tick log) before it is raised as `error(line, cause=...)`
    (`ActivityInterrupted` for a stop); a bug's line is recorded too, and the bug leaves as itself.
    `safe_at_end`: also go to the safe state when the block ends normally (collection, replay), logging any
    gripper that could not reach it. `note` ends the stop line (what was kept, how to go on), naming
    `note_settings`."""
    try:
        with stop_signals_as_interrupt():
            yield
    except (GripkitError, KeyboardInterrupt) as exc:
        if isinstance(exc, ActivityStopped) and exc.grippers_sent_safe:
            raise  # an inner guard has already stopped the grippers and said so
        raise _stopped(rig, activity, exc, where, on_stop, error, note, note_settings) from (
            None if isinstance(exc, KeyboardInterrupt) else exc)
    except BaseException as exc:
        # A bug, or a caller's own way out of its callback (evaluation stops a decided run so): not a fault to
        # word, and the CLI reports a bug as one; the grippers are made safe all the same, and `on_stop` still
        # records where and why (a tick log must not end without saying).
        problems = rig.go_safe()  # first: nothing said about the exception may keep the grippers from it
        if on_stop is not None:
            on_stop(_stop_line(rig, activity, f"{type(exc).__name__}: {one_line(exc)}", problems, where, note))
        raise
    if safe_at_end:
        for problem in rig.go_safe():
            log.warning(problem)


def _stopped(
    rig: Guarded,
    activity: str,
    exc: BaseException,
    where: Callable[[], str],
    on_stop: Callable[[str], None] | None,
    error: Callable[..., ActivityStopped],
    note: str,
    note_settings: tuple[str, ...],
) -> ActivityStopped:
    """Put the grippers in the safe state and say so in the one error the activity ends with."""
    problems = rig.go_safe()
    interrupted = isinstance(exc, KeyboardInterrupt)
    cause = stop_cause(exc) if interrupted else one_line(exc)
    line = _stop_line(rig, activity, cause, problems, where, note)
    if on_stop is not None:
        on_stop(line)
    stopped = ActivityInterrupted(line, cause=exc) if interrupted else error(line, cause=exc)
    stopped.grippers_sent_safe = True
    stopped.settings = (*stopped.settings, *note_settings)
    return stopped


def _stop_line(
    rig: Guarded, activity: str, cause: str, problems: list[str], where: Callable[[], str], note: str
) -> str:
    place = where()
    line = f"{activity}{' ' + place if place else ''}: {cause}; {rig.safe_state_line(problems)}"
    return f"{line}; {note}" if note else line
