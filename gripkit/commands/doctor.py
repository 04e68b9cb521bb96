"""`gripkit doctor`: check groups, latency timers, calibrations and the rig file; see `gripkit.host.doctor`."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add `doctor` to the root app."""
    app.command("doctor")(doctor)


def doctor(
    rig_file: Path | None = typer.Option(None, "--rig", help="Rig file to check (default: ./gripkit.toml).",
                                         show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print the checks as JSON."),
) -> None:
    """One line per check: ok, or the problem and its fix. Exit 0 when all are ok, else 1."""
    from gripkit.host.doctor import run_checks

    checks = run_checks(rig_file=rig_file)
    if as_json:
        typer.echo(json.dumps([c.to_json() for c in checks], indent=2))
    else:
        for check in checks:
            typer.echo(check.line())
        problems = sum(not c.ok for c in checks)
        typer.echo("all ok" if not problems else f"{problems} problem(s)")
    if any(not c.ok for c in checks):
        raise typer.Exit(1)
