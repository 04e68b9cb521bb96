"""`gripkit devices`: what is plugged in, and whether it is set up right.

Serial ports first (which one is likely the Robotiq adapter, its USB id and serial, and the FTDI latency
timer that triples cycle time when left at 16 ms), then GelSight Mini sensors by serial and stable path.
Each kind of device is one section of the table output and one key of the `--json` object.
`--write-rig FILE` drafts a rig file from what it found; `--snapshot DIR` saves one labelled frame per sensor.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:
    from rich.console import Console

    from gripkit.drivers.serial_ports import SerialPortInfo


def register(app: typer.Typer) -> None:
    """Add `devices` to the root app."""
    app.command("devices")(devices)


def devices(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
    write_rig: Path | None = typer.Option(
        None, "--write-rig", help="Draft a rig file (TOML) from the adapters and sensors found; never overwrites."
    ),
    snapshot: Path | None = typer.Option(
        None, "--snapshot", help="Save one frame per sensor as DIR/SERIAL.png, labelled with its serial and agent "
        "number (from --rig, else ./gripkit.toml if there is one); never overwrites."
    ),
    rig_file: Path | None = typer.Option(None, "--rig", help="With --snapshot: the rig file naming each agent."),
    sim: bool = typer.Option(False, "--sim", help="With --snapshot: the simulated rig's two sensors."),
) -> None:
    """List serial ports (Robotiq/FTDI adapters flagged, with their latency timer) and GelSight Mini sensors."""
    from rich.console import Console

    from gripkit.drivers.gelsight.sensor import list_sensors
    from gripkit.drivers.serial_ports import list_serial_ports, stable_port_path

    if snapshot is not None:
        if write_rig is not None:
            from gripkit.errors import UsageError

            raise UsageError("--write-rig and --snapshot are separate runs: draft the rig file first, then take "
                             "the snapshots with --rig FILE")
        for line in take_snapshots(snapshot, rig_file=rig_file, sim=sim):
            typer.echo(line)
        return
    if rig_file is not None or sim:
        from gripkit.errors import UsageError

        raise UsageError("--rig and --sim go with --snapshot DIR")
    ports = list_serial_ports()
    sensors = list_sensors()
    if write_rig is not None:
        gripper_ports = [stable_port_path(p.path) for p in ports if p.robotiq_likely]
        _write_rig(write_rig, gripper_ports, [s["serial"] for s in sensors])
    if as_json:
        report: dict[str, Any] = {"serial_ports": [port.to_json() for port in ports], "tactile_sensors": sensors}
        typer.echo(json.dumps(report, indent=2))
        return
    console = Console()
    show_serial_ports(console, ports)
    show_sensors(console, sensors)
    if write_rig is not None:
        console.print(f"Drafted {write_rig}: check agent order, limits and safe state before use.", highlight=False)


def take_snapshots(folder: Path, *, rig_file: Path | None, sim: bool) -> list[str]:
    """One labelled PNG per sensor (the simulated rig's, else every Mini plugged in); one line per file written,
    then one per sensor of the rig file that is not plugged in."""
    from gripkit.view.snapshot import check_snapshot_folder, label_text, save_snapshot

    if not folder.is_dir():
        check_snapshot_folder(folder, [])
    shots, notes = _sim_snapshots(folder, rig_file) if sim else _plugged_snapshots(folder, rig_file)
    return [f"{save_snapshot(folder, shot)}: {label_text(shot)}" for shot in shots] + notes


def _sim_snapshots(folder: Path, rig_file: Path | None):  # noqa: ANN202 - (list[Snapshot], list[str])
    from gripkit.rig.assembly import open_rig
    from gripkit.view.snapshot import Snapshot, check_snapshot_folder

    with open_rig(sim=True, rig_file=rig_file) as rig:
        check_snapshot_folder(folder, [s.serial for s in rig.sensors])
        return [Snapshot(s.serial, agent, s.read_latest().image) for agent, s in enumerate(rig.sensors, 1)], []


def _plugged_snapshots(folder: Path, rig_file: Path | None):  # noqa: ANN202 - (list[Snapshot], list[str])
    """Every Mini plugged in, numbered by the rig file (--rig, else ./gripkit.toml if there is one)."""
    from gripkit.drivers.gelsight.sensor import GelSightMini, list_sensors
    from gripkit.errors import DeviceNotFound
    from gripkit.rig.assembly import sensor_agents
    from gripkit.view.snapshot import Snapshot, check_snapshot_folder

    found = list_sensors()
    if not found:
        raise DeviceNotFound("no GelSight Mini found under /dev/v4l/by-id to take a snapshot of")
    agents = sensor_agents(rig_file)
    check_snapshot_folder(folder, [s["serial"] for s in found])
    shots = []
    for info in found:
        sensor = GelSightMini(serial=info["serial"], path=info["path"])
        try:
            sensor.start()
            shots.append(Snapshot(info["serial"], agents.get(info["serial"]), sensor.read_latest().image))
        finally:
            sensor.close()
    plugged = {s["serial"] for s in found}
    notes = [f"agent {agent} - sensor {serial}: not plugged in (no snapshot)"
             for serial, agent in agents.items() if serial not in plugged]
    return shots, notes


def _write_rig(path: Path, gripper_ports: list[str], sensor_serials: list[str]) -> None:
    from gripkit.errors import UsageError
    from gripkit.rig.config import draft_rig_file

    try:
        with open(path, "x") as handle:
            handle.write(draft_rig_file(gripper_ports, sensor_serials, drafted_by="`gripkit devices --write-rig`"))
    except FileExistsError:
        raise UsageError(f"{path} already exists; remove it or choose another --write-rig file") from None
    except OSError as exc:
        raise UsageError(f"cannot write rig file {path}: {exc.strerror or exc}") from None


def show_sensors(console: Console, sensors: list[dict[str, str]]) -> None:
    """The tactile-sensor section: serial and the stable path a rig file names."""
    from rich.table import Table

    if not sensors:
        console.print(
            "No GelSight Mini found under /dev/v4l/by-id. Plugged in? (`v4l2-ctl --list-devices` shows cameras)"
        )
        return
    table = Table(title="Tactile sensors", title_justify="left")
    for column in ("serial", "path", "device", "name"):
        table.add_column(column)
    for sensor in sensors:
        table.add_row(sensor["serial"], sensor["path"], sensor["device_node"], sensor["name"])
    console.print(table)


def show_serial_ports(console: Console, ports: list[SerialPortInfo]) -> None:
    """The serial-port section: a table, then the fix for any slow latency timer."""
    from rich.table import Table

    if not ports:
        console.print(
            "No serial ports found. Is the RS-485 adapter plugged in? (`dmesg | tail` shows it arriving)"
        )
        return
    table = Table(title="Serial ports", title_justify="left")
    for column in ("port", "USB id", "serial", "adapter", "latency timer", "description"):
        table.add_column(column)
    for port in ports:
        if port.latency_timer_ms is None:
            latency = "-"
        elif port.latency_ok:
            latency = f"{port.latency_timer_ms} ms"
        else:
            latency = f"[bold red]{port.latency_timer_ms} ms (slow)[/]"
        adapter = f"[bold]{port.adapter}[/]" if port.robotiq_likely else port.adapter
        table.add_row(
            port.path,
            port.usb_id or "-",
            port.serial_number or "-",
            adapter or "-",
            latency,
            port.description,
        )
    console.print(table)
    slow = [port for port in ports if not port.latency_ok]
    if slow:
        from gripkit.drivers.serial_ports import UDEV_RULE, UDEV_RULE_FILE, latency_timer_path, tty_name

        console.print(
            "FTDI latency timer above 1 ms makes every gripper exchange ~3x slower. Fix:", highlight=False
        )
        for port in slow:
            path = latency_timer_path(tty_name(port.path))
            console.print(f"  echo 1 | sudo tee {path}", highlight=False, markup=False)
        console.print(f"  for good, put this line in {UDEV_RULE_FILE} and replug:", highlight=False)
        console.print(f"  {UDEV_RULE}", highlight=False, markup=False)
