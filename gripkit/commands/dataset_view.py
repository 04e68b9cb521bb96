"""`gripkit dataset view DS [TRIAL]`: a recorded trial in the rerun viewer (or an .rrd), laid out as the live
view, on the recorded sensor timestamps. Added to the `dataset` group by `register(dataset_group)`."""

from __future__ import annotations

from pathlib import Path

import typer

from .view import CONNECT_HELP, SAVE_HELP


def register(dataset_group: typer.Typer) -> None:
    """Add `view` to the `dataset` command group."""
    dataset_group.command("view")(view)


def view(
    folder: Path = typer.Argument(..., help="Dataset folder."),
    trial: str | None = typer.Argument(None, help="Trial: trial_012, 012 or 12 (default: the last one)."),
    save: Path | None = typer.Option(None, "--save", help=SAVE_HELP),
    connect: str | None = typer.Option(None, "--connect", help=CONNECT_HELP),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --save file."),
) -> None:
    """Show a recorded trial's pairs, their differences from the trial's references, and both openings."""
    from ..collect.dataset import open_dataset
    from ..errors import DataError, Interrupted
    from ..interrupts import stop_signals_as_interrupt
    from ..view.recorded import sensor_serials, show_trial
    from ..view.rerun_log import open_writer
    from .view import check_target

    target = check_target(save, connect, force=force)
    dataset = open_dataset(folder)
    names = dataset.trial_names()
    if trial is None and not names:
        raise DataError(f"{folder}: no trials to view")
    chosen = dataset.trial(trial if trial is not None else names[-1])
    writer = open_writer(target, sensor_serials(dataset), recording_name=f"{folder.name}/{chosen.name}")
    try:
        with stop_signals_as_interrupt():
            pairs = show_trial(chosen, dataset.agents, writer)
    except KeyboardInterrupt:
        raise Interrupted(f"dataset view stopped by the user; {target.describe()} holds what was shown") from None
    finally:
        writer.close()
    typer.echo(f"{chosen.name}: {pairs} pair(s) {target.describe()}")
