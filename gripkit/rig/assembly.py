"""The one place rigs and grippers are opened: a real rig from a rig file, or the simulated rig for `--sim`.

Collection, control and replay receive the `Rig` this returns and never import the simulation; the commands
hand them what only the simulated rig has (`ground_truth_of`, `place_object_of`, `slip_probe_of`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from gripkit.clock import Clock, RealClock
from gripkit.drivers.agents import AGENTS, gripper_name
from gripkit.drivers.base import Gripper, GripperLimits, Rig, SafeState, TactileSensor
from gripkit.errors import LimitError, UsageError
from gripkit.rig.config import DEFAULT_RIG_FILE, GripperConfig, RigConfig, load_rig_file

if TYPE_CHECKING:
    from gripkit.control.loop.truth import GroundTruth
    from gripkit.drivers.robotiq.driver import Calibration, CalibrationStore, GripperAddress, RobotiqGripper

log = logging.getLogger(__name__)

NO_RIG_MESSAGE = (
    "no rig to run on: give a rig file, or use the simulated rig, or put a gripkit.toml in this folder: a rig "
    "draft writes one"
)
NO_RIG_SETTINGS = ("a rig file", "the simulated rig", "a rig draft")


def resolve_rig_file(rig_file: Path | None, *, cwd: Path | None = None) -> Path:
    """The rig file a command should use: `--rig`, else ./gripkit.toml; never a silent fallback to simulation."""
    if rig_file is not None:
        return rig_file
    candidate = (cwd or Path.cwd()) / DEFAULT_RIG_FILE
    if candidate.is_file():
        return candidate
    raise UsageError(NO_RIG_MESSAGE, settings=NO_RIG_SETTINGS)


def rig_file_if_any(rig_file: Path | None, *, cwd: Path | None = None) -> Path | None:
    """The rig file that names the devices, where one is optional: `--rig`, else ./gripkit.toml if there is one,
    else None (commands that work on unnamed devices too: `gripkit gripper`, `gripkit devices --snapshot`)."""
    if rig_file is not None:
        return rig_file
    candidate = (cwd or Path.cwd()) / DEFAULT_RIG_FILE
    return candidate if candidate.is_file() else None


def sensor_agents(rig_file: Path | None, *, cwd: Path | None = None) -> dict[str, int]:
    """Each sensor's agent number by its serial, as the rig file (`rig_file_if_any`) orders them; {} without one."""
    path = rig_file_if_any(rig_file, cwd=cwd)
    if path is None:
        return {}
    return {sensor.serial: agent for agent, sensor in zip(AGENTS, load_rig_file(path).sensors, strict=True)}


def open_rig(
    *,
    rig_file: Path | None = None,
    sim: bool = False,
    sim_object: str | None = None,
    realtime: bool = False,
    seed: int = 0,
    safe_state: SafeState | None = None,
    frame_latency_s: float = 0.0,
    catalog: Path | None = None,
) -> Rig:
    """Open the rig a command asked for, to use as `with open_rig(...) as rig:` (closed however the block ends).
    `frame_latency_s` is the
    simulated sensors' (a real sensor has its own); `catalog` a lab's own objects beside the simulated world's."""
    if sim:
        from gripkit.sim.rig import build_sim_rig

        if rig_file is None:
            return build_sim_rig(sim_object or "foam_block", realtime=realtime, seed=seed,
                                 safe_state=safe_state or SafeState.HOLD, frame_latency_s=frame_latency_s,
                                 catalog_path=catalog)
        config = load_rig_file(rig_file)  # a rehearsal in simulation under the lab's own limits and safe state
        return build_sim_rig(sim_object or "foam_block", realtime=realtime, seed=seed,
                             safe_state=safe_state or config.safe_state, limits=sim_limits_from(config),
                             frame_latency_s=frame_latency_s, catalog_path=catalog)
    config = load_rig_file(resolve_rig_file(rig_file))
    return open_real_rig(config, safe_state=safe_state)


def sim_limits_from(config: RigConfig) -> tuple[GripperLimits, GripperLimits]:
    """A rig file's limits for the simulated rig's grippers, which are 2F-85s: a file for other models or
    with limits past the simulated stroke is refused rather than silently clipped."""
    from gripkit.sim.rig import SIM_MODEL, sim_limits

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
    from gripkit.drivers.gelsight.sensor import GelSightMini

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
    recalibrating: bool = False,
) -> RobotiqGripper:
    """Connect to one gripper with its stored calibration (`stored_calibration`), within `cfg.limits`; the rig
    and `gripkit gripper` both open grippers here. `recalibrating`: with the nominal counts, without reading the
    stored entry (the one being replaced may be what is wrong).

    The limits are millimetres, enforced through the counts <-> mm calibration: with the model's nominal counts
    instead of this gripper's own, `min_opening_mm` could land millimetres closer than the sensors allow.
    """
    from gripkit.drivers.robotiq.driver import CalibrationStore, RobotiqGripper

    calibration = None if recalibrating else stored_calibration(cfg, store or CalibrationStore())
    gripper = RobotiqGripper.connect(
        gripper_address(cfg), slave_id=cfg.slave_id, model=cfg.model, name=name, limits=cfg.limits,
        clock=clock, serial=cfg.serial, calibration=calibration,
    )
    if calibration is None and warn_if_uncalibrated:
        log.warning(
            "%s (%s): no stored calibration, using the %s's nominal counts; calibrate it with empty jaws so its "
            "openings and limits are exact", name, cfg.where, cfg.model,
            extra={"settings": ("calibrate it with empty jaws",)},
        )
    return gripper


def gripper_address(cfg: GripperConfig) -> GripperAddress:
    """Where the rig file (or the command line) says the gripper is: a TCP address, else a serial port."""
    from gripkit.drivers.robotiq.driver import SerialAddress, TcpAddress

    if cfg.tcp:
        return TcpAddress(cfg.tcp[0], cfg.tcp[1])
    assert cfg.port is not None  # a gripper is named by a port or a tcp address
    return SerialAddress(cfg.port, cfg.baud)


# ------------------------------------------------------------------- a gripper named on the command line
@dataclass(frozen=True)
class NamedGripper:
    """A gripper named by its address (`gripkit gripper --port/--tcp`), matched against the rig file.

    `config` opens it: at the address as given, with the model, limits and serial of the rig file's entry
    for it, or the model's whole envelope where no entry names it (`rig_file` and `agent` None then)."""

    config: GripperConfig
    rig_file: Path | None
    agent: int | None

    @property
    def limited(self) -> bool:
        """Whether a rig file's limits govern it."""
        return self.agent is not None

    @property
    def where(self) -> str:
        return self.config.where

    def check_may_move(self, *, no_limits: bool, activity: str = "motion") -> None:
        """Refuse `activity` of a gripper no rig file names unless `no_limits` says so in so many words:
        nothing then keeps its fingers off the sensors (`close` presses them together)."""
        if self.limited:
            if no_limits:
                log.warning("lifting the limits is not needed: rig file %s names the gripper at %s (agent %d), "
                            "whose limits %s apply", self.rig_file, self.where, self.agent, _span(self.config.limits),
                            extra={"settings": ("lifting the limits",)})
            return
        stroke = f"0..{self.config.limits.max_opening_mm:g} mm"
        if not no_limits:
            raise LimitError(
                f"no rig file names the gripper at {self.where} (slave id {self.config.slave_id}), so no opening "
                f"limit keeps its fingers off the sensors: {activity} refused; add it to ./gripkit.toml, which a rig "
                f"draft writes, or give a rig file, or lift the limits to drive it over its whole {stroke} stroke",
                settings=("a rig draft", "a rig file", "lift the limits"),
            )
        log.warning("limits lifted: no rig file names the gripper at %s, so nothing limits its fingers (%s of "
                    "a %s); keep the sensors and hands clear", self.where, stroke, self.config.model,
                    extra={"settings": ("limits lifted",)})

    def full_stroke(self) -> GripperConfig:
        """The config with the model's whole envelope (calibration drives the fingers to both ends)."""
        from gripkit.drivers.robotiq.codec import model_profile, whole_envelope

        return replace(self.config, limits=whole_envelope(model_profile(self.config.model)))


def name_gripper(
    *,
    port: str | None,
    tcp: str | None,
    slave_id: int,
    baud: int,
    model: str | None = None,
    serial: str | None = None,
    rig_file: Path | None = None,
    cwd: Path | None = None,
) -> NamedGripper:
    """The gripper at `port` (a serial port) or `tcp` ("HOST:PORT"), matched against the rig file (`rig_file`,
    else ./gripkit.toml if there is one) by what the address reaches, not how it is spelled
    (`GripperConfig.is_gripper`). A `model` or `serial` contradicting the matching entry is refused (counts
    would map to the wrong millimetres, limits included); an explicit `rig_file` that names no such gripper too.
    """
    from gripkit.drivers.robotiq.bus import DEFAULT_MODEL
    from gripkit.drivers.robotiq.codec import model_profile, whole_envelope
    from gripkit.rig.config import check_device_path, parse_host_port

    if (port is None) == (tcp is None):
        raise UsageError("name the gripper with either a serial port or a TCP address; the device listing shows the "
                         "ports", settings=("a serial port", "a TCP address", "the device listing"))
    try:
        if port is not None:
            check_device_path(port, "the given serial port")
        address = parse_host_port(tcp, "the given TCP address") if tcp is not None else None
    except UsageError as exc:
        exc.settings = (*exc.settings, "the given serial port" if port is not None else "the given TCP address")
        raise
    profile = model_profile(model or DEFAULT_MODEL)
    named = GripperConfig(port=port, tcp=address, slave_id=slave_id, baud=baud, model=profile.model,
                          serial=serial or None, limits=whole_envelope(profile))
    path = rig_file_if_any(rig_file, cwd=cwd)
    if path is None:
        return NamedGripper(named, None, None)
    config = load_rig_file(path)
    matches = [(agent, cfg) for agent, cfg in zip(AGENTS, config.grippers, strict=True) if cfg.is_gripper(named)]
    if not matches:
        if rig_file is not None:
            raise UsageError(f"rig file {path} names no gripper at {named.where} with slave id {slave_id}"
                             + (f" or serial {serial}" if serial else ""))
        return NamedGripper(named, None, None)
    if len(matches) > 1:
        raise UsageError(f"the gripper at {named.where} with serial {serial} matches both grippers of rig file "
                         f"{path} (one by its address, one by its serial); check the given serial",
                         settings=("the given serial",))
    agent, cfg = matches[0]
    if model is not None and profile.model != cfg.model:
        raise UsageError(f"the given model {model} contradicts rig file {path}, which names the gripper at "
                         f"{cfg.where} a {cfg.model}", settings=("the given model",))
    if serial and cfg.serial and serial != cfg.serial:
        raise UsageError(f"the given serial {serial} contradicts rig file {path}, which names the gripper at "
                         f"{cfg.where} serial {cfg.serial}", settings=("the given serial",))
    if cfg.slave_id != slave_id:
        raise UsageError(f"the given slave id {slave_id} contradicts rig file {path}, which gives the gripper with "
                         f"serial {cfg.serial} slave id {cfg.slave_id}", settings=("the given slave id",))
    return NamedGripper(replace(named, model=cfg.model, serial=cfg.serial, limits=cfg.limits), path, agent)


def _span(limits: GripperLimits) -> str:
    return f"{limits.min_opening_mm:g}..{limits.max_opening_mm:g} mm"


def stored_calibration(cfg: GripperConfig, store: CalibrationStore) -> Calibration | None:
    """The calibration stored for a gripper: by its serial, else by the address `gripkit gripper calibrate`
    saved it under (the port as written or the device it links to, with the slave id). One measured on another
    model is refused."""
    from gripkit.drivers.robotiq.driver import calibration_key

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
    from gripkit.sim.rig import SimulatedRig

    return rig.ground_truth if isinstance(rig, SimulatedRig) else None


def slip_probe_of(rig: Rig) -> Callable[[int], bool] | None:
    """Whether an agent's grip still holds without sliding, as the simulated world knows it (collection records
    the widest opening that still holds); on hardware nothing tells (None: the routine's measured width)."""
    from gripkit.sim.rig import SimulatedRig

    return rig.simulation.world.holds if isinstance(rig, SimulatedRig) else None


def place_object_of(rig: Rig) -> Callable[[], None] | None:
    """What puts the object back between the open fingers before each grasp: the simulated world does it;
    on hardware the operator does (None)."""
    from gripkit.sim.rig import SimulatedRig

    return rig.place_object if isinstance(rig, SimulatedRig) else None
