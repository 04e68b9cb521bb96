"""`gripkit sim ...`: simulated devices the real drivers talk to.

`sim gripper` serves one emulated Robotiq 2F (on the wall clock) on a new pseudo-terminal or a TCP port
and prints its address as the first line of stdout, so a script or test can start it and point
`gripkit gripper --port` (or `--tcp`) at it. More `sim` commands join `sim_app` below.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from gripkit import params
from gripkit.rig.bus import MODEL, SLAVE_ID
from gripkit.sim import settings

if TYPE_CHECKING:
    from gripkit.clock import Clock
    from gripkit.sim.gripper_model import GripperModel

sim_app = typer.Typer(help="Run simulated devices that the real drivers can talk to.", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    """Add the `sim` group to the root app."""
    app.add_typer(sim_app, name="sim")


@sim_app.command("gripper")
def sim_gripper(
    model: str = params.option(MODEL),
    slave_id: int = params.option(SLAVE_ID),
    object_width: float | None = typer.Option(
        None, "--object-width", help="Put an elastic object this wide (mm) between the fingers."
    ),
    stiffness: float = params.option(settings.STIFFNESS, "--stiffness"),
    object_name: str | None = typer.Option(
        None, "--object", help="Put a catalog object (e.g. wood_block, banana) between the fingers instead."
    ),
    tcp: int | None = typer.Option(
        None,
        "--tcp",
        help="Serve RTU over TCP on this port (0 picks a free one) instead of a pseudo-terminal.",
    ),
    host: str = typer.Option("127.0.0.1", "--host", help="With --tcp: the address to listen on."),
) -> None:
    """Serve one emulated gripper until Ctrl-C; prints its device path (or HOST:PORT) first."""
    from gripkit.clock import RealClock
    from gripkit.commands._names import check_model
    from gripkit.commands._numbers import TCP_PORT, Span, check
    from gripkit.drivers.robotiq.codec import model_profile
    from gripkit.errors import UsageError
    from gripkit.sim.gripper_model import ElasticObject, GripperModel
    from gripkit.sim.robotiq_emulator import RobotiqEmulator

    check_model(model)
    profile = model_profile(model)
    params.check_flag(SLAVE_ID, slave_id)
    check("--object-width", object_width, Span(0, profile.stroke_mm, "mm (the stroke)", low_open=True))
    if object_width is not None and object_width == profile.stroke_mm:
        raise UsageError(f"--object-width {object_width!r}: must be less than the {profile.stroke_mm:g} mm stroke")
    params.check_flag(settings.STIFFNESS, stiffness, "--stiffness")
    check("--tcp", tcp, TCP_PORT)
    if object_name is not None and object_width is not None:
        raise UsageError("give --object or --object-width, not both")
    clock = RealClock()
    load = ElasticObject(object_width, stiffness) if object_width is not None else None
    model = GripperModel(profile.model, clock, load=load)
    if object_name is not None:
        load = _catalog_jaw(object_name, model, clock)
        model.load = load
        object_width = None
    emulator = RobotiqEmulator(model, slave_id=slave_id)
    stop = threading.Event()
    stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in stops}
    try:
        with emulator:
            if tcp is None:
                address = emulator.serve_pty()
            else:
                bound_host, bound_port = emulator.serve_tcp(host, tcp)
                address = f"{bound_host}:{bound_port}"
            sys.stdout.write(address + "\n")
            sys.stdout.flush()
            what = (
                f"object {object_name}" if object_name else
                f"object {object_width:g} mm" if object_width is not None else "empty jaws"
            )
            sys.stderr.write(
                f"gripkit: emulated {profile.model} (slave id {slave_id}, {what}) on {address}; "
                "Ctrl-C to stop\n"
            )
            sys.stderr.flush()
            while not stop.wait(0.2):
                pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _catalog_jaw(object_name: str, model: GripperModel, clock: Clock) -> Any:
    """A catalog object in the world, held at its other end by a partner gripper 1 mm into it, so this
    gripper feels the object's real contact mechanics (gel and object in series)."""
    from gripkit.sim.catalog import get_object
    from gripkit.sim.world import World

    obj = get_object(object_name)
    if obj.is_empty:
        return None
    world = World(obj, clock)
    world.attach_opening(1, model.opening_mm)
    world.attach_opening(2, lambda _t: max(obj.width_mm - 1.0, 0.0))
    return world.jaw(1)


@sim_app.command("snapshot")
def sim_snapshot(
    object_name: str = typer.Option(..., "--object", help="Catalog object, e.g. wood_block, banana, pvc_pipe."),
    width: float = typer.Option(..., "--width", help="Both grippers' opening in mm."),
    out: Path = typer.Option(..., "--out", help="PNG file to write (both sensors side by side)."),
    seed: int = params.option(settings.SENSOR_SEED),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out file."),
) -> None:
    """Write both simulated sensors' frames side by side, with both grippers at one opening around an object."""
    from gripkit.commands._numbers import Span, check
    from gripkit.commands._outputs import check_output_file
    from gripkit.sim.rig import sim_limits
    from gripkit.sim.snapshot import write_snapshot

    check("--width", width, Span(0, sim_limits().max_opening_mm, "mm (the simulated 2F-85's stroke)"))
    params.check_flag(settings.SENSOR_SEED, seed)
    check_output_file(out, "--out", force=force, suffix=".png")
    path = write_snapshot(object_name, width, out, seed=seed, overwrite=force)
    typer.echo(str(path))
