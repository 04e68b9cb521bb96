"""`gripkit setup udev`: write (or print) the udev rules a rig needs; see `gripkit.host.udev` for what they do."""

from __future__ import annotations

from pathlib import Path

import typer

setup_app = typer.Typer(help="Set up this machine for the rig (udev rules).", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    """Add the `setup` group to the root app."""
    app.add_typer(setup_app, name="setup")


@setup_app.command("udev")
def setup_udev(
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the rules instead of writing them."),
    out: Path | None = typer.Option(None, "--out", "-o", show_default=False,
                                    help="Write the rules here (default: /etc/udev/rules.d/99-gripkit.rules, root)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing rules file."),
) -> None:
    """FTDI latency timer 1 ms, and /dev/gripkit-gripper-SERIAL and /dev/gripkit-mini-SERIAL links."""
    from gripkit.commands._outputs import check_output_file
    from gripkit.host.udev import RELOAD, RULES_FILE, check_rules_path, discovered, gripper_link, write_rules

    text = discovered(written_by="`gripkit setup udev`")
    if dry_run:
        typer.echo(text, nl=False)
        return
    path = out or RULES_FILE
    check_rules_path(path)
    check_output_file(path, "--out", force=force)
    write_rules(text, path, force=force)
    typer.echo(f"wrote {path}")
    if out is None:
        typer.echo(f"load them: {RELOAD}; then name grippers {gripper_link('SERIAL')} in the rig file")
    else:
        typer.echo(f"install them: sudo cp {path} {RULES_FILE.parent}/ && {RELOAD}")
