"""`gripkit doctor`: check groups, latency timers, calibrations and the rig file; see `gripkit.host.doctor`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gripkit.commands._flags import add_flags, command_line

if TYPE_CHECKING:
    from gripkit.host.doctor import Check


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
        typer.echo(json.dumps([check.to_json(*written(check)) for check in checks], indent=2))
    else:
        for check in checks:
            typer.echo(check.line(*written(check)))
        problems = sum(not c.ok for c in checks)
        typer.echo("all ok" if not problems else f"{problems} problem(s)")
    if any(not c.ok for c in checks):
        raise typer.Exit(1)


def written(check: Check) -> tuple[str, str]:
    """A check's detail and fix as the command line speaks: each setting it names with its flag, and a fix that is
    one of gripkit's steps as the command line to copy."""
    from gripkit.host.doctor import Step

    fix = check.fix
    if isinstance(fix, Step):
        root = "sudo " if fix.as_root else ""
        fix = f"{fix.before}{root}{command_line(fix.step, fix.given)}{fix.after}"
    else:
        fix = add_flags(fix, check.settings)
    return add_flags(check.detail, check.settings), fix
