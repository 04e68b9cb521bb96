"""The one place rigs and grippers are opened: a real rig from a rig file, or the simulated rig for `--sim`.

Collection, control and replay receive the `Rig` this returns and never import the simulation; the commands
hand them what only the simulated rig has (`ground_truth_of`, `place_object_of`, `slip_probe_of`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from .clock import Clock, RealClock
from .config import DEFAULT_RIG_FILE, GripperConfig, RigConfig, load_rig_file
from .drivers.agents import AGENTS, gripper_name
from .drivers.base import Gripper, GripperLimits, Rig, SafeState, TactileSensor
from .errors import UsageError

if TYPE_CHECKING:
    from .control.loop.truth import GroundTruth
    from .drivers.robotiq import Calibration, CalibrationStore, GripperAddress, RobotiqGripper

log = logging.getLogger(__name__)

NO_RIG_MESSAGE = (
    "no rig to run on: pass --rig RIG.toml, put a gripkit.toml in this folder "
    "(draft one with `gripkit devices --write-rig`), or add --sim for the simulated rig"
)


def resolve_rig_file(rig_file: Path | None, *, cwd: Path | None = None) -> Path:
    """The rig file a command should use: `--rig`, else ./gripkit.toml; never a silent fallback to simulation."""
    if rig_file is not None:
        return rig_file
    candidate = (cwd or Path.cwd()) / DEFAULT_RIG_FILE
    if candidate.is_file():
        return candidate
    raise UsageError(NO_RIG_MESSAGE)


def open_rig(
    *,
    rig_file: Path | None = None,
    sim: bool = False,
    sim_object: str | None = None,
    realtime: bool = False,
    seed: int = 0,
    safe_state: SafeState | None = None,
    frame_latency_s: float = 0.0,
) -> Rig:
    """Open the rig a command asked for; the caller owns it and must `close()` it. `frame_latency_s` is the
    simulated sensors' (a real sensor has its own)."""
    if sim:
        from .sim.rig import build_sim_rig

        if rig_file is None:
            return build_sim_rig(sim_object or "foam_block", realtime=realtime, seed=seed,
                                 safe_state=safe_state or SafeState.HOLD, frame_latency_s=frame_latency_s)
        config = load_rig_file(rig_file)  # a rehearsal in simulation under the lab's own limits and safe state
        return build_sim_rig(sim_object or "foam_block", realtime=realtime, seed=seed,
                             safe_state=safe_state or config.safe_state, limits=sim_limits_from(config),
                             frame_latency_s=frame_latency_s)
    config = load_rig_file(resolve_rig_file(rig_file))
    return open_real_rig(config, safe_state=safe_state)


def sim_limits_from(config: RigConfig) -> tuple[GripperLimits, GripperLimits]:
    """A rig file's limits for the simulated rig's grippers, which are 2F-85s: a file for other models or
    with limits past the simulated stroke is refused rather than silently clipped."""
    from .sim.rig import SIM_MODEL, sim_limits

    stroke = sim_limits().max_opening_mm
    for agent, cfg in zip(AGENTS, config.grippers, strict=True):
        if cfg.model != SIM_MODEL:
            raise UsageError(f"{config.source}: agent {agent}'s gripper is a {cfg.model}; the simulated rig has "
                             f"{SIM_MODEL} grippers, so it cannot rehearse this rig file")
        if cfg.limits.max_opening_mm > stroke:
            raise UsageError(f"{config.source}: agent {agent}'s max_opening_mm {cfg.limits.max_opening_mm:g} is past "
                             f"the simulated {SIM_MODEL}'s {stroke:g} mm stroke")
    return config.grippers[0].limits, config.grippers[1].limits


def open_real_rig(config: RigConfig, *, clock: Clock | None = None, safe_state: SafeState | None = None) -> Rig:
    """Connect to both grippers and start both sensors of a rig file; undo what was opened on failure."""
    from .drivers.gelsight import GelSightMini

    clock = clock or RealClock()
    opened: list[Gripper | TactileSensor] = []
    try:
        grippers: list[Gripper] = []
        for agent, cfg in zip(AGENTS, config.grippers, strict=True):
            gripper = open_rig_gripper(cfg, agent, clock)
            opened.append(gripper)
            grippers.append(gripper)
        sensors: list[TactileSensor] = []
        for sensor_cfg in config.sensors:
            sensor = GelSightMini(serial=sensor_cfg.serial, path=sensor_cfg.path, clock=clock)
            sensor.start()
            opened.append(sensor)
            sensors.append(sensor)
    except BaseException:
        for device in reversed(opened):
            try:
                device.close()
            except Exception:  # noqa: BLE001 - the original error is the one to report
                pass
        raise
    return Rig(
        grippers=(grippers[0], grippers[1]),
        sensors=(sensors[0], sensors[1]),
        clock=clock,
        safe_state=safe_state or config.safe_state,
    )


def open_rig_gripper(
    cfg: GripperConfig, agent: int, clock: Clock, store: CalibrationStore | None = None
) -> RobotiqGripper:
    """Connect to agent `agent`'s gripper of a rig file (`open_gripper`), warning when it was never calibrated."""
    return open_gripper(cfg, name=gripper_name(agent), clock=clock, store=store, warn_if_uncalibrated=True)


def open_gripper(
    cfg: GripperConfig,
    *,
    name: str = "gripper",
    clock: Clock | None = None,
    store: CalibrationStore | None = None,
    warn_if_uncalibrated: bool = False,
) -> RobotiqGripper:
    """Connect to one gripper with its stored calibration (`stored_calibration`), within `cfg.limits`; the rig
    and `gripkit gripper` both open grippers here.

    The limits are millimetres, enforced through the counts <-> mm calibration: with the model's nominal counts
    instead of this gripper's own, `min_opening_mm` could land millimetres closer than the sensors allow.
    """
    from .drivers.robotiq import CalibrationStore, RobotiqGripper

    calibration = stored_calibration(cfg, store or CalibrationStore())
    gripper = RobotiqGripper.connect(
        gripper_address(cfg), slave_id=cfg.slave_id, model=cfg.model, name=name, limits=cfg.limits,
        clock=clock, serial=cfg.serial, calibration=calibration,
    )
    if calibration is None and warn_if_uncalibrated:
        log.warning(
            "%s (%s): no stored calibration, using the %s's nominal counts; calibrate it with empty jaws "
            "(`gripkit gripper calibrate`) so its openings and limits are exact", name, cfg.where, cfg.model
        )
    return gripper


def gripper_address(cfg: GripperConfig) -> GripperAddress:
    """Where the rig file (or the command line) says the gripper is: a TCP address, else a serial port."""
    from .drivers.robotiq import SerialAddress, TcpAddress

    if cfg.tcp:
        return TcpAddress(cfg.tcp[0], cfg.tcp[1])
    assert cfg.port is not None  # a gripper is named by a port or a tcp address
    return SerialAddress(cfg.port, cfg.baud)


def stored_calibration(cfg: GripperConfig, store: CalibrationStore) -> Calibration | None:
    """The calibration stored for a gripper: by its serial, else by the address `gripkit gripper calibrate`
    saved it under (the port as written or the device it links to, with the slave id). One measured on another
    model is refused."""
    from .drivers.robotiq import calibration_key

    if cfg.tcp:
        addresses = [f"{cfg.tcp[0]}:{cfg.tcp[1]}"]
    else:
        assert cfg.port is not None
        addresses = list(dict.fromkeys((cfg.port, os.path.realpath(cfg.port))))
    keys = [cfg.serial] if cfg.serial else []
    keys += [calibration_key(None, address, cfg.slave_id) for address in addresses]
    for key in keys:
        calibration = store.load(key, model=cfg.model)
        if calibration is not None:
            return calibration
    return None


# ---------------------------------------------------------------------------- what only a simulated rig has
def ground_truth_of(rig: Rig) -> GroundTruth | None:
    """The simulated world's state, for the closed loop's log and report; None on hardware, where slip, damage
    and drops are not observable."""
    from .sim.rig import SimulatedRig

    return rig.ground_truth if isinstance(rig, SimulatedRig) else None


def slip_probe_of(rig: Rig) -> Callable[[int], bool] | None:
    """Whether an agent's grip still holds without sliding, as the simulated world knows it (collection records
    the widest opening that still holds); on hardware nothing tells (None: the routine's measured width)."""
    from .sim.rig import SimulatedRig

    return rig.simulation.world.holds if isinstance(rig, SimulatedRig) else None


def place_object_of(rig: Rig) -> Callable[[], None] | None:
    """What puts the object back between the open fingers before each grasp: the simulated world does it;
    on hardware the operator does (None)."""
    from .sim.rig import SimulatedRig

    return rig.place_object if isinstance(rig, SimulatedRig) else None
