"""`gripkit dataset view [TRIAL] --dataset DS`: a recorded trial in the rerun viewer (or an .rrd), laid out as the live
view, on the recorded sensor timestamps. Added to the `dataset` group by `register(dataset_group)`."""

from __future__ import annotations

from pathlib import Path

import typer

from gripkit.commands.view import CONNECT_HELP, SAVE_HELP


def register(dataset_group: typer.Typer) -> None:
    """Add `view` to the `dataset` command group."""
    dataset_group.command("view")(view)


def view(
    trial: str | None = typer.Argument(None, help="Trial: trial_012, 012 or 12 (default: the last one)."),
    old_trial: str | None = typer.Argument(None, hidden=True),
    folder: Path = typer.Option(Path("dataset"), "--dataset", "-d", help="Dataset folder or .h5 pack (as replay)."),
    save: Path | None = typer.Option(None, "--display-save", help=SAVE_HELP),
    connect: str | None = typer.Option(None, "--display-connect", help=CONNECT_HELP),
    old_save: Path | None = typer.Option(None, "--save", hidden=True, help="Old name of --display-save."),
    old_connect: str | None = typer.Option(None, "--connect", hidden=True, help="Old name of --display-connect."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --display-save file."),
) -> None:
    """Show a recorded trial's pairs, their differences from the trial's references, and both openings."""
    trial, folder = _old_order(trial, old_trial, folder)
    from gripkit.commands.view import check_target, old_view_names
    from gripkit.dataset import open_dataset
    from gripkit.errors import DataError, Interrupted
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.view.recorded import sensor_serials, show_trial
    from gripkit.view.rerun_log import open_writer

    save, connect = old_view_names(old_save, save, old_connect, connect)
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


def _old_order(first: str | None, second: str | None, folder: Path) -> tuple[str | None, Path]:
    """The old order `dataset view DS [TRIAL]`, kept one release with a warning: the trial first, as in replay."""
    import logging

    given = Path(first) if first is not None else None
    if second is None and (given is None or not ((given / "dataset.json").is_file() or given.suffix == ".h5")):
        return first, folder
    logging.getLogger("gripkit.dataset").warning(
        "dataset view DS TRIAL is now dataset view TRIAL --dataset DS (the order replay uses); the old order goes "
        "in the next release")
    return second, Path(str(first))
