"""Shell completion of the names gripkit takes: materials, catalog objects, trials and serial ports.

The completers are attached by option name to every command after registration (`attach`), so each command
module stays as it is and a new `--object` option completes without anyone remembering to wire it. They read
the TOML files and folders directly (no numpy, no dataset reader): a completion runs at every Tab press, and a
broken file must give no candidates rather than an error in the middle of a command line.
"""

from __future__ import annotations

import inspect
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import typer

from gripkit.errors import GripkitError


def _toml_keys(path: Path | Any, table: str | None = None) -> list[str]:
    from gripkit.files.safe_read import MIB, FileKind, read_toml  # on Tab only: `--help` does not pay for it

    try:  # a file given on the command line by the bounded reader: a FIFO must not hang the shell's Tab
        kind = FileKind("a presets file", MIB, GripkitError)
        data = read_toml(path, kind) if isinstance(path, Path) else tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, GripkitError):
        return []
    if table is not None:
        data = data.get(table, {})
    return sorted(name for name, value in data.items() if isinstance(value, dict)) if isinstance(data, dict) else []


def materials(ctx: typer.Context, incomplete: str) -> list[str]:
    """The presets of `--materials FILE` when given, else the built-in `protocols/materials.toml`."""
    given = (ctx.params or {}).get("materials") if ctx is not None else None
    path = Path(given) if given else resources.files("gripkit.protocols") / "materials.toml"
    return [name for name in _toml_keys(path) if name.startswith(incomplete)]


def objects(incomplete: str) -> list[str]:
    """The simulated world's catalog (`gripkit/sim/objects.toml`)."""
    path = resources.files("gripkit.sim") / "objects.toml"
    return [name for name in _toml_keys(path, "objects") if name.startswith(incomplete)]


def trials(ctx: typer.Context, incomplete: str) -> list[str]:
    """Trial folders of the `--dataset` typed before (default ./dataset)."""
    root = Path((ctx.params or {}).get("dataset") or "dataset") if ctx is not None else Path("dataset")
    try:
        names = sorted(entry.name for entry in os.scandir(root) if entry.is_dir() and entry.name.startswith("trial_"))
    except OSError:
        return []
    return [name for name in names if name.startswith(incomplete)]


def serial_ports(incomplete: str) -> list[str]:
    """Stable by-id names first (what a rig file should name), then what pyserial lists."""
    return ports_under(Path("/dev/serial/by-id"), incomplete)


def ports_under(by_id_dir: Path, incomplete: str) -> list[str]:
    found: list[str] = []
    try:
        found += sorted(str(by_id_dir / entry.name) for entry in os.scandir(by_id_dir))
    except OSError:
        pass
    try:
        from serial.tools import list_ports

        found += sorted(port.device for port in list_ports.comports())
    except (ImportError, OSError):
        pass
    return [port for port in dict.fromkeys(found) if port.startswith(incomplete)]


def object_list(incomplete: str) -> list[str]:
    """`--objects a,b,`: complete the last name of a comma-separated list."""
    head, _, last = incomplete.rpartition(",")
    prefix = f"{head}," if head else ""
    return [prefix + name for name in objects(last)]


COMPLETERS = {"--material": materials, "--object": objects, "--objects": object_list, "--port": serial_ports}
"""Option name -> completer; `attach` sets these wherever the option appears."""
ARGUMENTS = {("replay", "trial"): trials}
"""(command, parameter) -> completer for positional arguments."""


def attach(app: typer.Typer) -> None:
    """Give every registered option named in `COMPLETERS` (and argument in `ARGUMENTS`) its completer, unless
    it already has one. Runs before typer builds the click commands, so it only touches the option records."""
    for info in app.registered_commands:
        _attach(info.name or getattr(info.callback, "__name__", ""), info.callback)
    if app.registered_callback is not None:
        _attach("", app.registered_callback.callback)
    for group in app.registered_groups:
        if group.typer_instance is not None:
            attach(group.typer_instance)


def _attach(command: str, callback: Any) -> None:
    if callback is None:
        return
    for param_name, parameter in inspect.signature(callback).parameters.items():
        default = parameter.default
        if isinstance(default, typer.models.OptionInfo):
            completer = next((COMPLETERS[d] for d in default.param_decls or () if d in COMPLETERS), None)
        elif isinstance(default, typer.models.ArgumentInfo):
            completer = ARGUMENTS.get((command, param_name))
        else:
            continue
        if completer is not None and default.autocompletion is None:
            default.autocompletion = completer
