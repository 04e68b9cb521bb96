"""`gripkit gripper ...`: drive one Robotiq 2F by hand (activate, calibrate, move, open, close, status).

Every command names the gripper with `--port PORT` (RS-485 adapter) or `--tcp HOST:PORT` (RTU over TCP,
e.g. a UR tool port or `gripkit sim gripper --tcp`). Where a rig file (`gripkit gripper --rig RIG.toml ...`,
or ./gripkit.toml) names that gripper, its model and configured limits apply, so `close` stops at the sensors'
safe minimum; otherwise `--model` (default 2F-85) and its whole envelope do. Requests outside the limits are
refused before anything is sent. Calibrations are stored by the gripper's serial where the rig file gives one,
else per "port:slave id", in the calibration file ($GRIPKIT_CALIBRATION, default
~/.config/gripkit/calibration.json), and used by later commands and by the rig.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:
    from ..config import GripperConfig
    from ..drivers.base import GripperLimits, GripperStatus
    from ..drivers.robotiq import RobotiqGripper

gripper_app = typer.Typer(
    help="Drive one Robotiq 2F gripper: activate, calibrate, move, open, close, status.",
    no_args_is_help=True,
)

log = logging.getLogger(__name__)


def register(app: typer.Typer) -> None:
    """Add the `gripper` group to the root app."""
    app.add_typer(gripper_app, name="gripper")


_rig_file: list[Path] = []
"""The `--rig` given to the group, if any (a CLI process runs one command)."""


@gripper_app.callback()
def _group(
    rig: Path | None = typer.Option(
        None, "--rig", help="Rig file whose limits apply to the named gripper (default: ./gripkit.toml if present)."
    ),
) -> None:
    """Drive one Robotiq 2F gripper: activate, calibrate, move, open, close, status."""
    _rig_file[:] = [rig] if rig is not None else []


PORT = typer.Option(None, "--port", help="Serial port of the RS-485 adapter (see `gripkit devices`).")
TCP = typer.Option(
    None, "--tcp", help="HOST:PORT of RTU-over-TCP instead of --port (UR tool port, emulator)."
)
SLAVE_ID = typer.Option(9, "--slave-id", help="Modbus slave id (Robotiq default 9).")
BAUD = typer.Option(115200, "--baud", help="Baud rate (Robotiq default 115200).")
MODEL = typer.Option(
    None, "--model", help="Gripper model: 2F-85 or 2F-140 (default: the rig file's for this gripper, else 2F-85)."
)
TIMEOUT = typer.Option(10.0, "--timeout", help="Seconds to wait for activation or motion.")
SPEED = typer.Option(None, "--speed", help="Finger speed in mm/s (default: half the model's top speed).")
FORCE = typer.Option(None, "--force", help="Force setting in percent 0..100 (default 25).")
NO_WAIT = typer.Option(False, "--no-wait", help="Send the command and return without waiting for the motion.")

_SWEEP_WARNING = ("activation sweeps the fingers fully open and fully closed ({stroke}), whatever the limits: "
                  "keep hands, objects and the sensors' gels clear")


@gripper_app.command("activate")
def activate(
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    reset: bool = typer.Option(
        False, "--reset", help="Reset first (clears a latched fault; re-activates even an active gripper)."
    ),
    timeout: float = TIMEOUT,
) -> None:
    """Activate the gripper (left alone if it is already active)."""
    _check_timeout(timeout)
    with _connect(port, tcp, slave_id, baud, model) as gripper:
        before = gripper.status()
        if before.activated and not reset and not before.fault_major:
            typer.echo(f"already active: left alone ({_summary(before)})")
            return
        if reset or not before.fault_major:  # a latched fault without --reset is refused: nothing sweeps
            _warn(_SWEEP_WARNING.format(stroke=f"0..{gripper.profile.stroke_mm:g} mm of a {gripper.model}"))
        status = gripper.activate(timeout, reset=reset)
        typer.echo(f"activated ({_summary(status)})")


@gripper_app.command("calibrate")
def calibrate(
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    timeout: float = TIMEOUT,
    full_stroke: bool = typer.Option(
        False, "--full-stroke",
        help="Calibrate although a rig file limits this gripper's opening (take the sensors off first: the "
        "fingers close fully).",
    ),
) -> None:
    """With EMPTY jaws: open and close fully, record the position counts, store them for this gripper."""
    from ..drivers.robotiq import CalibrationStore
    from ..drivers.robotiq_codec import model_profile
    from ..errors import LimitError

    _check_timeout(timeout)
    _check_link(slave_id, baud)
    model, limits = _envelope(model, port, tcp, slave_id)
    stroke_mm = model_profile(model).stroke_mm
    if (limits.min_opening_mm > 0 or limits.max_opening_mm < stroke_mm) and not full_stroke:
        raise LimitError(
            f"the rig file limits the gripper at {port or tcp} to {limits.min_opening_mm:g}..{limits.max_opening_mm:g}"
            " mm (its sensors' safe range), and calibration drives the fingers fully open and closed; take the "
            "sensors off, empty the jaws and add --full-stroke"
        )
    with _connect(port, tcp, slave_id, baud, model, full_stroke=full_stroke) as gripper:
        _warn("calibration opens and closes the fingers fully: the jaws must be empty")
        calibration = gripper.calibrate(timeout)
        store = CalibrationStore()
        store.save(gripper.calibration_key, calibration, model=gripper.model)
        typer.echo(
            f"calibrated {gripper.calibration_key}: {calibration.counts_open} counts open, "
            f"{calibration.counts_closed} closed (saved in {store.path})"
        )


@gripper_app.command("move")
def move(
    width: float = typer.Option(..., "--width", help="Finger opening to go to, in mm."),
    speed: float | None = SPEED,
    force: float | None = FORCE,
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    no_wait: bool = NO_WAIT,
    timeout: float = TIMEOUT,
) -> None:
    """Move the fingers to an opening (checked against the limits before anything is sent)."""
    _move(width, speed, force, port, tcp, slave_id, baud, model, no_wait, timeout)


@gripper_app.command("open")
def open_(
    speed: float | None = SPEED,
    force: float | None = FORCE,
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    no_wait: bool = NO_WAIT,
    timeout: float = TIMEOUT,
) -> None:
    """Open the fingers fully."""
    _check_link(slave_id, baud)
    width = _envelope(model, port, tcp, slave_id)[1].max_opening_mm
    _move(width, speed, force, port, tcp, slave_id, baud, model, no_wait, timeout)


@gripper_app.command("close")
def close(
    speed: float | None = SPEED,
    force: float | None = FORCE,
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    no_wait: bool = NO_WAIT,
    timeout: float = TIMEOUT,
) -> None:
    """Close the fingers (they stop on an object at the force setting)."""
    _check_link(slave_id, baud)
    width = _envelope(model, port, tcp, slave_id)[1].min_opening_mm
    _move(width, speed, force, port, tcp, slave_id, baud, model, no_wait, timeout)


@gripper_app.command("status")
def status(
    port: str | None = PORT,
    tcp: str | None = TCP,
    slave_id: int = SLAVE_ID,
    baud: int = BAUD,
    model: str | None = MODEL,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Read and print the gripper status."""
    with _connect(port, tcp, slave_id, baud, model) as gripper:
        current = gripper.status()
        if as_json:
            data = current.to_json()
            data.update(
                model=gripper.model,
                slave_id=slave_id,
                connection=tcp if tcp else port,
                link=gripper.link_state.value,
            )
            typer.echo(json.dumps(data))
            return
        typer.echo(_summary(current))
        typer.echo(
            f"activated {current.activated}, going {current.going}, "
            f"requested {current.requested_opening_mm:.1f} "
            f"mm, counts {current.position_counts} (requested {current.requested_counts}), link "
            f"{gripper.link_state.value}"
        )


# ------------------------------------------------------------------------------------ helpers
def _move(
    width: float,
    speed: float | None,
    force: float | None,
    port: str | None,
    tcp: str | None,
    slave_id: int,
    baud: int,
    model: str | None,
    no_wait: bool,
    timeout: float,
) -> None:
    if not no_wait:
        _check_timeout(timeout)
    _check_link(slave_id, baud)
    _check_request(width, speed, force, *_envelope(model, port, tcp, slave_id))
    if _rig_gripper(port, tcp, slave_id) is None:  # once per command, before anything moves
        _warn(f"no rig file names the gripper at {port or tcp}, so no opening limit keeps its fingers off the "
              "sensors (`close` presses them together); add it to ./gripkit.toml (`gripkit devices --write-rig "
              "gripkit.toml`) or pass --rig FILE")
    with _connect(port, tcp, slave_id, baud, model) as gripper:
        current = gripper.move(width, speed_mm_s=speed, force_pct=force)
        if not no_wait:
            current = gripper.wait_motion(timeout)
        typer.echo(_summary(current))


def _envelope(model: str | None, port: str | None, tcp: str | None, slave_id: int) -> tuple[str, GripperLimits]:
    """The model and limits of this gripper: the rig file's where it names the gripper (a `--model` that
    contradicts it is refused: counts would map to the wrong millimetres, limits included), else `--model`
    (default 2F-85) with the model's whole envelope."""
    from ..drivers.robotiq_codec import model_profile, whole_envelope
    from ..errors import UsageError

    _check_named(port, tcp)  # first: what follows (and a command's warnings) name the gripper
    configured = _rig_gripper(port, tcp, slave_id)
    if configured is not None:
        path, cfg = configured
        if model is not None and model_profile(model).model != cfg.model:
            raise UsageError(
                f"--model {model} contradicts rig file {path}, which names the gripper at {cfg.where} a {cfg.model}"
            )
        return cfg.model, cfg.limits
    profile = model_profile(model or "2F-85")
    return profile.model, whole_envelope(profile)


def _rig_gripper(port: str | None, tcp: str | None, slave_id: int) -> tuple[Path, GripperConfig] | None:
    """The rig file (--rig, else ./gripkit.toml if present) and its entry for this gripper, if it names it."""
    from ..config import DEFAULT_RIG_FILE, check_device_path, load_rig_file, parse_host_port
    from ..errors import UsageError

    if port is not None:
        check_device_path(port, "--port")
    explicit = bool(_rig_file)
    path = _rig_file[0] if explicit else DEFAULT_RIG_FILE
    if not explicit and not path.is_file():
        return None
    config = load_rig_file(path)
    address = parse_host_port(tcp, "--tcp") if tcp is not None else None
    for gripper in config.grippers:
        same_port = (
            port is not None and gripper.port is not None and os.path.realpath(gripper.port) == os.path.realpath(port)
        )
        if (same_port or (address is not None and gripper.tcp == address)) and gripper.slave_id == slave_id:
            return path, gripper
    if explicit:
        raise UsageError(f"rig file {path} names no gripper at {port or tcp} with slave id {slave_id}")
    return None


def _check_request(
    width: float, speed: float | None, force: float | None, model: str, limits: GripperLimits
) -> None:
    """Refuse an out-of-range request before connecting, so nothing at all is sent."""
    from ..drivers.robotiq_codec import force_pct_to_rfr, model_profile, speed_mm_s_to_rsp

    profile = model_profile(model)
    limits.check(width, limits.max_speed_mm_s if speed is None else speed, 0.0 if force is None else force)
    if speed is not None:
        speed_mm_s_to_rsp(speed, profile)
    if force is not None:
        force_pct_to_rfr(force)


def _check_timeout(timeout: float) -> None:
    """A wait needs a positive, finite time-out: checked before anything is sent, so a bad one moves nothing."""
    from ._numbers import WAIT_S, check

    check("--timeout", timeout, WAIT_S)


def _check_link(slave_id: int, baud: int) -> None:
    """The rig file's ranges for the link settings, before any port is opened (a baud rate of 0 divided by
    zero in the driver; a negative one read as a missing adapter)."""
    from ._numbers import BAUD, SLAVE_ID, check

    check("--slave-id", slave_id, SLAVE_ID)
    check("--baud", baud, BAUD)



def _check_named(port: str | None, tcp: str | None) -> None:
    """Exactly one of --port and --tcp names the gripper."""
    from ..errors import UsageError

    if (port is None) == (tcp is None):
        raise UsageError("name the gripper with either --port PORT or --tcp HOST:PORT (see `gripkit devices`)")


def _connect(
    port: str | None, tcp: str | None, slave_id: int, baud: int, model: str | None, *, full_stroke: bool = False
) -> RobotiqGripper:
    """Open the named gripper within its limits (`full_stroke`: the model's whole envelope, for calibration),
    the way the rig opens its grippers (`gripkit.rig.open_gripper`: the same calibration lookup by serial or
    address, refusing one measured on another model)."""
    from ..rig import open_gripper

    _check_link(slave_id, baud)
    _check_named(port, tcp)
    return open_gripper(_named_gripper(port, tcp, slave_id, baud, model, full_stroke=full_stroke))


def _named_gripper(
    port: str | None, tcp: str | None, slave_id: int, baud: int, model: str | None, *, full_stroke: bool
) -> GripperConfig:
    """The gripper the flags name, as a rig file entry: at the flags' address, with the model, limits and serial
    of the rig file's entry for it where there is one."""
    from ..config import GripperConfig, parse_host_port
    from ..drivers.robotiq_codec import model_profile, whole_envelope

    configured = _rig_gripper(port, tcp, slave_id)
    model, limits = _envelope(model, port, tcp, slave_id)
    if full_stroke:
        limits = whole_envelope(model_profile(model))
    return GripperConfig(
        port=port, tcp=parse_host_port(tcp, "--tcp") if tcp is not None else None, slave_id=slave_id, baud=baud,
        model=model, serial=configured[1].serial if configured is not None else None, limits=limits,
    )


def _summary(current: GripperStatus) -> str:
    fault = f", fault 0x{current.fault:02X} {current.fault_text}" if current.fault else ""
    state = current.object.value if current.going else ("stopped" if current.activated else "not activated")
    return f"width {current.opening_mm:.1f} mm, {state}, current {current.current_ma:.0f} mA{fault}"


def _warn(message: str) -> None:
    log.warning(message)
