"""`gripkit gripper ...`: drive one Robotiq 2F by hand (activate, calibrate, move, open, close, status).

Every command names the gripper with `--port PORT` (RS-485 adapter) or `--tcp HOST:PORT` (RTU over TCP,
e.g. a UR tool port or `gripkit sim gripper --tcp`). Where a rig file (`gripkit gripper --rig RIG.toml ...`,
or ./gripkit.toml) names that gripper, however its address is spelled (`gripkit.rig.assembly.name_gripper`), its model
and configured limits apply, so `close` stops at the sensors' safe minimum; a gripper no rig file names moves
only with `--no-limits` (then over its model's whole envelope). Requests outside the limits are refused before
anything is sent; a stop signal or fault mid-motion stops the fingers where they are (docs/safety.md).
Calibrations are stored by the gripper's serial where the rig file gives one, else per "port:slave id", in the
calibration file ($GRIPKIT_CALIBRATION, default ~/.config/gripkit/calibration.json), and used by later
commands and by the rig.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, get_type_hints

import typer

from gripkit import params
from gripkit.rig import bus, motion

if TYPE_CHECKING:
    from gripkit.drivers.base import GripperLimits, GripperStatus
    from gripkit.drivers.robotiq.driver import RobotiqGripper
    from gripkit.rig.assembly import NamedGripper
    from gripkit.rig.config import GripperConfig

T = TypeVar("T")

gripper_app = typer.Typer(
    help="Drive one Robotiq 2F gripper: activate, calibrate, move, open, close, status.",
    no_args_is_help=True,
)

log = logging.getLogger(__name__)


def register(app: typer.Typer) -> None:
    """Add the `gripper` group to the root app."""
    app.add_typer(gripper_app, name="gripper")


@gripper_app.callback()
def _group(
    ctx: typer.Context,
    rig: Path | None = typer.Option(
        None, "--rig", help="Rig file whose limits apply to the named gripper (default: ./gripkit.toml if present)."
    ),
) -> None:
    """Drive one Robotiq 2F gripper: activate, calibrate, move, open, close, status."""
    ctx.obj = _Group(rig)


class _Group:
    """What the group's own options hold for its command: click hands it down as the command context's `obj`."""

    def __init__(self, rig_file: Path | None) -> None:
        self.rig_file = rig_file



PORT = typer.Option(None, "--port", help="Serial port of the RS-485 adapter (see `gripkit devices`).")
TCP = typer.Option(
    None, "--tcp", help="HOST:PORT of RTU-over-TCP instead of --port (UR tool port, emulator)."
)
SLAVE_ID = params.option(bus.SLAVE_ID)
BAUD = params.option(bus.BAUD)
MODEL = params.option(bus.MODEL, given_default=None, lead="Unless the rig file names this gripper's: ")
"""None: the rig file's model for this gripper, else the spec's."""
SERIAL = typer.Option(
    None, "--serial", help="The gripper's serial (as the rig file's `serial`): finds its rig file entry and "
    "calibration wherever it is plugged in."
)
TIMEOUT = params.option(motion.TIMEOUT, "--timeout")
SPEED = params.option(motion.SPEED, "--speed")
FORCE = params.option(motion.FORCE, "--force-pct", given_default=None)
"""None: the driver asks for its default force, capped by the gripper's limit."""
OLD_FORCE = typer.Option(None, "--force", hidden=True, help="Old name of --force-pct.")
"""Elsewhere --force means overwrite; a gripper's force has the rig file's name."""
NO_WAIT = typer.Option(False, "--no-wait", help="Send the command and return without waiting for the motion.")
NO_LIMITS = typer.Option(
    False, "--no-limits",
    help="Drive a gripper no rig file names over its whole stroke (nothing keeps the fingers off the sensors).",
)

_SWEEP_WARNING = ("activation sweeps the fingers fully open and fully closed ({stroke}), whatever the limits: "
                  "keep hands, objects and the sensors' gels clear")


# ------------------------------------------------------------------------------------ option groups
@dataclasses.dataclass(frozen=True, kw_only=True)
class _Address:
    """The options that name the gripper, the same in every command (each field's default is its option)."""

    port: str | None = PORT
    tcp: str | None = TCP
    slave_id: int = SLAVE_ID
    baud: int = BAUD
    model: str | None = MODEL
    serial: str | None = SERIAL

    def named(self, ctx: typer.Context) -> NamedGripper:
        """The gripper these options name, matched against the rig file (the group's `--rig`, else ./gripkit.toml)
        by the library (`gripkit.rig.assembly.name_gripper`); the link settings are checked first, before any port
        is opened."""
        from gripkit.commands._names import check_model
        from gripkit.rig.assembly import name_gripper

        _check_link(self.slave_id, self.baud)
        check_model(self.model)
        group = ctx.find_object(_Group)
        return name_gripper(port=self.port, tcp=self.tcp, slave_id=self.slave_id, baud=self.baud, model=self.model,
                            serial=self.serial, rig_file=None if group is None else group.rig_file)


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Motion:
    """The options of the motion commands (move, open, close), in the order they list them."""

    speed: float | None = SPEED
    force: float | None = FORCE
    old_force: float | None = OLD_FORCE
    address: _Address
    no_wait: bool = NO_WAIT
    timeout: float = TIMEOUT
    no_limits: bool = NO_LIMITS


def _with_option_groups(command: Callable[..., None]) -> Callable[..., None]:
    """`command` as typer reads it: a parameter typed with an option group (`_Address`, `_Motion`) stands for
    the group's options, in their place, and the command is called with the group built from them; so a group's
    options are declared once (the way `gripkit train` builds its signature from the settings)."""
    hints = get_type_hints(command)
    groups: dict[str, type] = {}
    parameters: list[inspect.Parameter] = []
    for name, parameter in inspect.signature(command).parameters.items():
        if _is_group(hints[name]):
            groups[name] = hints[name]
            parameters += _options(hints[name])
        else:
            parameters.append(parameter.replace(kind=inspect.Parameter.KEYWORD_ONLY, annotation=hints[name]))

    @functools.wraps(command)
    def with_groups(**given: Any) -> None:
        for name, group in groups.items():
            given[name] = _gathered(group, given)
        command(**given)

    with_groups.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]
    with_groups.__annotations__ = {parameter.name: parameter.annotation for parameter in parameters}
    return with_groups


def _is_group(kind: object) -> bool:
    return kind in (_Address, _Motion)


def _options(group: type) -> list[inspect.Parameter]:
    """The group's options in order, a group inside it standing for its own."""
    options = []
    for name, kind, option in _fields(group):
        options += _options(kind) if _is_group(kind) else [
            inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=kind)]
    return options


def _gathered(group: type, given: dict[str, Any]) -> Any:
    """The group built from the options given (each taken out of `given`)."""
    return group(**{name: _gathered(kind, given) if _is_group(kind) else given.pop(name)
                    for name, kind, _ in _fields(group)})


@functools.cache
def _fields(group: type) -> list[tuple[str, Any, Any]]:
    """Each field of the group: its name, its type and its default (the option)."""
    hints = get_type_hints(group)
    return [(field.name, hints[field.name], field.default) for field in dataclasses.fields(group)]


@gripper_app.command("activate")
@_with_option_groups
def activate(
    ctx: typer.Context,
    address: _Address,
    reset: bool = typer.Option(
        False, "--reset", help="Reset first (clears a latched fault; re-activates even an active gripper)."
    ),
    timeout: float = TIMEOUT,
) -> None:
    """Activate the gripper (left alone if it is already active)."""
    _check_timeout(timeout)
    named = address.named(ctx)
    with _connect(named.config) as gripper:
        before = gripper.status()
        if before.activated and not reset and not before.fault_major:
            typer.echo(f"already active: left alone ({_summary(before)})")
            return
        if reset or not before.fault_major:  # a latched fault without --reset is refused: nothing sweeps
            _warn(_SWEEP_WARNING.format(stroke=f"0..{gripper.profile.stroke_mm:g} mm of a {gripper.model}"))
        status = gripper.activate(timeout, reset=reset)
        typer.echo(f"activated ({_summary(status)})")


@gripper_app.command("calibrate")
@_with_option_groups
def calibrate(
    ctx: typer.Context,
    address: _Address,
    timeout: float = TIMEOUT,
    full_stroke: bool = typer.Option(
        False, "--full-stroke",
        help="Calibrate although a rig file limits this gripper's opening (take the sensors off first: the "
        "fingers close fully).",
    ),
    no_limits: bool = NO_LIMITS,
) -> None:
    """With EMPTY jaws: open and close fully, record the position counts, store them for this gripper."""
    from gripkit.drivers.robotiq.codec import model_profile
    from gripkit.drivers.robotiq.driver import CalibrationStore
    from gripkit.errors import LimitError

    _check_timeout(timeout)
    named = address.named(ctx)
    named.check_may_move(no_limits=no_limits, activity="calibration")
    limits = named.config.limits
    if (limits.min_opening_mm > 0 or limits.max_opening_mm < model_profile(named.config.model).stroke_mm) and (
            not full_stroke):
        raise LimitError(
            f"rig file {named.rig_file} limits the gripper at {named.where} to {limits.min_opening_mm:g}.."
            f"{limits.max_opening_mm:g} mm (its sensors' safe range), and calibration drives the fingers fully "
            "open and closed; take the sensors off, empty the jaws and add --full-stroke"
        )
    with _connect(named.full_stroke(), recalibrating=True) as gripper:
        _warn("calibration opens and closes the fingers fully: the jaws must be empty")
        calibration = _guarded(gripper, f"calibration at {named.where}", lambda: gripper.calibrate(timeout))
        store = CalibrationStore()
        store.save(gripper.calibration_key, calibration, model=gripper.model)
        typer.echo(
            f"calibrated {gripper.calibration_key}: {calibration.counts_open} counts open, "
            f"{calibration.counts_closed} closed (saved in {store.path})"
        )


@gripper_app.command("move")
@_with_option_groups
def move(
    ctx: typer.Context,
    width: float = typer.Option(..., "--width", help="Finger opening to go to, in mm."),
    *,
    motion: _Motion,
) -> None:
    """Move the fingers to an opening (checked against the limits before anything is sent)."""
    _move(motion.address.named(ctx), "move", width, motion)


@gripper_app.command("open")
@_with_option_groups
def open_(ctx: typer.Context, motion: _Motion) -> None:
    """Open the fingers fully."""
    named = motion.address.named(ctx)
    _move(named, "open", named.config.limits.max_opening_mm, motion)


@gripper_app.command("close")
@_with_option_groups
def close(ctx: typer.Context, motion: _Motion) -> None:
    """Close the fingers (they stop on an object at the force setting)."""
    named = motion.address.named(ctx)
    _move(named, "close", named.config.limits.min_opening_mm, motion)


@gripper_app.command("status")
@_with_option_groups
def status(
    ctx: typer.Context,
    address: _Address,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Read and print the gripper status."""
    with _connect(address.named(ctx).config) as gripper:
        current = gripper.status()
        if as_json:
            data = current.to_json()
            data.update(
                model=gripper.model,
                slave_id=address.slave_id,
                connection=address.tcp if address.tcp else address.port,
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
def _move(named: NamedGripper, command: str, width: float, motion: _Motion) -> None:
    """Check everything before connecting (a refused request sends nothing), then move inside the guarded path:
    a stop signal or a fault mid-motion stops the fingers where they are."""
    speed, force = motion.speed, _force(motion.old_force, motion.force)
    if not motion.no_wait:
        _check_timeout(motion.timeout)
    _check_request(width, speed, force, named.config.model, named.config.limits)
    named.check_may_move(no_limits=motion.no_limits)
    with _connect(named.config) as gripper:

        def moved() -> GripperStatus:
            current = gripper.move(width, speed_mm_s=speed, force_pct=force)
            return current if motion.no_wait else gripper.wait_motion(motion.timeout)

        typer.echo(_summary(_guarded(gripper, f"gripper {command} at {named.where}", moved)))


def _guarded(gripper: RobotiqGripper, activity: str, action: Callable[[], T]) -> T:
    """`action` on the one guarded path (`gripkit.guard`): Ctrl-C, SIGTERM, SIGHUP or a fault stop the fingers
    where they are and end the command in one line (exit 130 for a signal)."""
    from gripkit.drivers.base import SingleGripper
    from gripkit.guard import guarded

    with guarded(SingleGripper(gripper), activity):
        return action()


def _check_request(
    width: float, speed: float | None, force: float | None, model: str, limits: GripperLimits
) -> None:
    """Refuse an out-of-range request before connecting, so nothing at all is sent."""
    from gripkit.drivers.robotiq.codec import force_pct_to_rfr, model_profile, speed_mm_s_to_rsp

    params.check_flag(motion.SPEED, speed, "--speed")
    params.check_flag(motion.FORCE, force, "--force-pct")
    profile = model_profile(model)
    limits.check(width, limits.max_speed_mm_s if speed is None else speed, 0.0 if force is None else force)
    if speed is not None:
        speed_mm_s_to_rsp(speed, profile)
    if force is not None:
        force_pct_to_rfr(force)


def _force(old: float | None, force: float | None) -> float | None:
    from gripkit.commands._names import renamed

    return renamed("--force", "--force-pct", old, force, "--force means overwrite in every other command")


def _check_timeout(timeout: float) -> None:
    """A wait needs a positive, finite time-out: checked before anything is sent, so a bad one moves nothing."""
    params.check_flag(motion.TIMEOUT, timeout, "--timeout")


def _check_link(slave_id: int, baud: int) -> None:
    """The rig file's ranges for the link settings, before any port is opened (a baud rate of 0 divided by
    zero in the driver; a negative one read as a missing adapter)."""
    params.check_flag(bus.SLAVE_ID, slave_id)
    params.check_flag(bus.BAUD, baud)


def _connect(config: GripperConfig, *, recalibrating: bool = False) -> RobotiqGripper:
    """Open the named gripper the way the rig opens its grippers (`gripkit.rig.assembly.open_gripper`: the same
    calibration lookup by serial or address, refusing one measured on another model or implausible)."""
    from gripkit.rig.assembly import open_gripper

    return open_gripper(config, recalibrating=recalibrating)


def _summary(current: GripperStatus) -> str:
    fault = f", fault 0x{current.fault:02X} {current.fault_text}" if current.fault else ""
    state = current.object.value if current.going else ("stopped" if current.activated else "not activated")
    return f"width {current.opening_mm:.1f} mm, {state}, current {current.current_ma:.0f} mA{fault}"


def _warn(message: str) -> None:
    log.warning(message)
