"""`gripkit view`: both sensors live, beside their difference from the no-contact reference, with both openings
and the frame rate, in the rerun viewer or an .rrd file (the `view` extra). Also the pieces `collect --display`,
`run-controller --display` and `dataset view` share: the destination options, checked before anything opens,
and the stream with its drop-counting sink."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import typer

from gripkit import params
from gripkit.console import note
from gripkit.view.settings import WATCH_DURATION

if TYPE_CHECKING:
    from gripkit.drivers.base import Rig
    from gripkit.view.sink import ViewSink
    from gripkit.view.target import ViewTarget

SAVE_HELP = "Record the view to this .rrd file (open it later with `rerun FILE.rrd`); never overwrites unless --force."
CONNECT_HELP = "Stream the view to a rerun viewer elsewhere, e.g. rerun+http://HOST:9876/proxy."
DISPLAY_HELP = "Show both sensors, their differences and the openings live in the rerun viewer (the view extra)."
DISPLAY_SAVE_HELP = "Record the live view to this .rrd (implies --display)."
DISPLAY_CONNECT_HELP = "Stream the live view to a rerun viewer at rerun+http://HOST:9876/proxy (implies --display)."

log = logging.getLogger(__name__)


T = TypeVar("T")


def register(app: typer.Typer) -> None:
    """Add `view` to the root app."""
    app.command("view")(view)


def view(
    sim: bool = typer.Option(False, "--sim", help="Watch the simulated rig instead of hardware."),
    sim_object: str | None = typer.Option(None, "--object", help="With --sim: the catalog object between the fingers."),
    rig_file: Path | None = typer.Option(None, "--rig", help="Rig file (default: ./gripkit.toml)."),
    save: Path | None = typer.Option(None, "--display-save", help=SAVE_HELP),
    connect: str | None = typer.Option(None, "--display-connect", help=CONNECT_HELP),
    old_save: Path | None = typer.Option(None, "--save", hidden=True, help="Old name of --display-save."),
    old_connect: str | None = typer.Option(None, "--connect", hidden=True, help="Old name of --display-connect."),
    duration: float | None = params.option(WATCH_DURATION, "--duration"),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --display-save file."),
    realtime: bool = typer.Option(
        True, "--realtime/--no-realtime",
        help="With --sim: pace the simulation to the wall clock, as a rig runs (--no-realtime: as fast as this "
             "machine goes; a --display-save file still holds every pair).",
    ),
) -> None:
    """Show both sensors side by side with their difference from the no-contact reference (taken at the start:
    nothing may touch the gels then), each gripper's opening and the frame rate. Never moves a gripper."""
    from gripkit.errors import Interrupted, UsageError
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.rig.assembly import open_rig
    from gripkit.view.live import watch_rig

    params.check_flag(WATCH_DURATION, duration, "--duration")
    if sim_object is not None and not sim:
        raise UsageError("--object needs --sim (a real rig holds whatever you put in it)")
    if not realtime and not sim:
        raise UsageError("--no-realtime needs --sim (a real rig always runs on the wall clock)")
    save, connect = old_view_names(old_save, save, old_connect, connect)
    target = check_target(save, connect, force=force)
    with stop_signals_as_interrupt(), open_rig(rig_file=rig_file, sim=sim, sim_object=sim_object,
                                               realtime=realtime) as rig:
        # nothing else runs here: the view waits for its file rather than leave a pair out of it
        with live_view(rig, target, "gripkit view", record_may_wait=True) as sink:
            try:
                pairs = watch_rig(rig, sink, duration_s=duration)
            except KeyboardInterrupt:
                raise Interrupted(f"view stopped by the user after {sink.offered} pair(s); the grippers were "
                                  f"not moved; {target.describe()}") from None
    typer.echo(f"viewed {pairs} pair(s): {target.describe()}")


def require_view_extra() -> None:
    """One line naming the extra when rerun is missing: before any device or file is opened."""
    from gripkit.view.rerun_log import require_rerun

    require_rerun()


def old_view_names(old_save: Path | None, save: Path | None, old_connect: str | None,
                   connect: str | None) -> tuple[Path | None, str | None]:
    """`--save` and `--connect`, the old names of `--display-save` and `--display-connect`."""
    from gripkit.commands._names import renamed

    why = "the name run-controller and collect use"
    return (renamed("--save", "--display-save", old_save, save, why),
            renamed("--connect", "--display-connect", old_connect, connect, why))


def check_target(save: Path | None, connect: str | None, *, force: bool, save_option: str = "--display-save",
                 connect_option: str = "--display-connect") -> ViewTarget:
    """The view's destinations, refused in one line before anything opens: an existing or misplaced file,
    a URL that is not a rerun viewer's, no viewer to spawn here."""
    from gripkit.commands._outputs import check_output_file
    from gripkit.errors import UsageError
    from gripkit.view.target import (
        CONNECT_SCHEMES,
        DEFAULT_VIEWER_URL,
        ViewTarget,
        check_viewer_can_start,
        check_viewer_reachable,
    )

    require_view_extra()
    if save is not None:
        check_output_file(save, save_option, force=force, suffix=".rrd")
    if connect is not None and not (connect.startswith(CONNECT_SCHEMES) and connect.rstrip("/").endswith("/proxy")):
        raise UsageError(f"{connect_option} {connect!r}: not a rerun viewer's address (like {DEFAULT_VIEWER_URL})")
    if connect is not None:
        check_viewer_reachable(connect, connect_option)
    target = ViewTarget(save, connect)
    if target.spawn:
        check_viewer_can_start(save_option, connect_option)
    return target


def display_target(display: bool, save: Path | None, connect: str | None, *, force: bool) -> ViewTarget | None:
    """The `--display`, `--display-save`, `--display-connect` of a command that works on the rig (collect,
    run-controller), checked before anything opens; None without them."""
    if not (display or save or connect):
        return None
    return check_target(save, connect, force=force)


@contextmanager
def work_display(
    rig: Rig, target: ViewTarget | None, name: str, adapter: Callable[[Rig, ViewSink], T]
) -> Iterator[T | None]:
    """The --display view during work: `adapter(rig, sink)` turns the command's progress or ticks into frames
    handed to the viewer's own thread; None without --display."""
    if target is None:
        yield None
        return
    with live_view(rig, target, name) as sink:
        yield adapter(rig, sink)


@contextmanager
def live_view(rig: Rig, target: ViewTarget, name: str, *, record_may_wait: bool | None = None) -> Iterator[ViewSink]:
    """The rig's stream and its sink for the block; afterwards one line on stderr: what was recorded and shown,
    and what was left out. The file gets every frame: the producer waits for it when `record_may_wait` (default:
    on a simulated rig, whose clock does not run on meanwhile), a real rig's routine never does."""
    import uuid

    from gripkit.clock import SimClock
    from gripkit.view.rerun_log import open_writer
    from gripkit.view.sink import ViewSink

    serials = [sensor.serial for sensor in rig.sensors]
    same = str(uuid.uuid4())  # the file and the live view are one recording
    writers = {}
    try:
        for part in ("live", "recording"):  # a viewer that cannot start is found before the file is created
            if getattr(target, part) is not None:
                writers[part] = open_writer(getattr(target, part), serials, recording_name=name, recording_id=same)
    except BaseException:
        for opened in writers.values():
            opened.close()
        raise
    waits = isinstance(rig.clock, SimClock) if record_may_wait is None else record_may_wait
    with ViewSink(writers.get("live"), writers.get("recording"), record_may_wait=waits) as sink:
        yield sink
    note(log, sink.summary(recorded_to=str(target.save), shown_in=_shown_in(target)))


def _shown_in(target: ViewTarget) -> str:
    return f"the viewer at {target.connect}" if target.connect else "the rerun viewer"
