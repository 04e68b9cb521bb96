"""The `gripkit` command: a thin shell that parses, prints and turns every failure into one line.

Commands live in `gripkit.commands.*`; each imports its heavy dependencies inside the command body so
that `gripkit --help` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from gripkit import __version__
from gripkit.commands import (
    collect,
    completion,
    control,
    dataset,
    devices,
    doctor,
    evaluate,
    gripper,
    help_format,
    plot,
    replay,
    setup,
    sim,
    train,
    view,
    weights,
)
from gripkit.commands._flags import add_flags, with_flags
from gripkit.console import configure_logging, printable_line
from gripkit.errors import GripkitError, Interrupted
from gripkit.interrupts import raise_early_stop, stop_cause, stop_signals_as_interrupt

app = typer.Typer(
    name="gripkit",
    help="Drive, simulate, record and control a bi-manual tactile grasping rig "
    "(two Robotiq 2F grippers, two GelSight Mini sensors).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gripkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, show_default=False,
                                help="More detail on stderr (-vv: debug)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only warnings and errors on stderr (no notes or bars)."),
    log_file: Path | None = typer.Option(None, "--log-file", help="Also append every message, timestamped, here."),
) -> None:
    """Drive, simulate, record and control a bi-manual tactile grasping rig."""
    configure_logging(verbose=verbose, quiet=quiet, log_file=log_file, words=add_flags)


for _module in (devices, gripper, sim, collect, dataset, train, weights, control, replay, evaluate, plot, setup,
                doctor, view):
    _module.register(app)
completion.attach(app)
help_format.show_flags_as_flags()


def fail(message: str, exit_code: int) -> None:
    """Print one line to stderr and exit; the only way gripkit reports an error."""
    sys.stderr.write(f"gripkit: error: {printable_line(message) or 'unknown error'}\n")
    sys.stderr.flush()
    raise SystemExit(exit_code)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, never show a traceback. Stop signals (Ctrl-C, SIGTERM, SIGHUP) are taken from
    the start, so one that comes before a command has set up its own clean-up still ends in one line, exit 130."""
    configure_logging(words=add_flags)
    try:
        with stop_signals_as_interrupt():
            raise_early_stop()  # a signal that came while gripkit was starting (`gripkit.__main__`)
            result = app(args=argv, standalone_mode=False, prog_name="gripkit")  # completion: _GRIPKIT_COMPLETE
    except GripkitError as exc:
        fail(with_flags(exc), exc.exit_code)
    except KeyboardInterrupt as exc:
        fail(f"interrupted: {stop_cause(exc)}", Interrupted.exit_code)
    except typer.Abort:
        fail(f"interrupted: {stop_cause()}", Interrupted.exit_code)
    except typer.TyperException as exc:  # usage errors: unknown option, missing argument, bad value
        message = exc.format_message()
        if not message.strip():  # a group called without a command: typer has printed its help already
            raise SystemExit(exc.exit_code) from None
        fail(f"{message} (see --help)", exc.exit_code)
    except OSError as exc:
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        fail(f"{exc.strerror or exc}{where}", 1)
    except Exception as exc:  # noqa: BLE001 - the last line of defence against a traceback
        fail(f"internal error: {type(exc).__name__}: {exc} (please report this)", 70)
    # Without standalone mode, typer returns the code of an explicit `typer.Exit` (and 130 on Ctrl-C).
    if isinstance(result, int) and result:
        if result == Interrupted.exit_code:
            fail(f"interrupted: {stop_cause()}", Interrupted.exit_code)
        raise SystemExit(result)


if __name__ == "__main__":
    main()
