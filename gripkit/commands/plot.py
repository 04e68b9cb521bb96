"""`gripkit plot RUN.jsonl --out FILE`: the figure of a closed-loop run from its tick log."""

from __future__ import annotations

from pathlib import Path

import typer

from gripkit import params
from gripkit.figures.output import DPI


def register(app: typer.Typer) -> None:
    """Add `plot` to the root app."""
    app.command("plot")(plot)


def plot(
    log_file: Path = typer.Argument(..., metavar="RUN.jsonl", help="A tick log written by `run-controller --log`.",
                                    show_default=False),
    out: Path = typer.Option(..., "--out", "-o", help="The figure: .png, .pdf or .svg by the extension.",
                             show_default=False),
    dpi: int = params.option(DPI),
    partial: bool = typer.Option(False, "--partial", help="Plot a log cut short (a killed run) up to its last tick."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out."),
) -> None:
    """Plot a run's openings, commands, predictions, phases, velocities, contact, currents and (simulated) truth."""
    from gripkit.commands._outputs import check_dpi, check_plot_file
    from gripkit.control.loop.run_log import read_run_log
    from gripkit.figures.run import plot_run

    check_dpi(dpi)
    check_plot_file(out, "--out", force=force)
    log = read_run_log(log_file, partial=partial)
    plot_run(log, out, dpi=dpi)
    typer.echo(f"plot of {len(log.ticks)} ticks ({log.outcome}) written to {out}")
