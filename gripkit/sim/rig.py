"""The simulated rig: one world, two emulated Robotiq grippers the real driver talks to, two simulated sensors.

The grippers are the production `RobotiqGripper` speaking Modbus RTU over loopback TCP to emulated slaves
whose fingers move in the shared `World`; the sensors render that world's contact state. With the default
free-running `SimClock` the rig runs faster than real time; `realtime=True` runs it on the wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..clock import Clock, RealClock, SimClock
from ..config import default_limits
from ..drivers.base import GripperLimits, Rig, SafeState
from ..drivers.robotiq import RobotiqGripper
from ..errors import UsageError
from .catalog import get_object
from .gripper_model import GripperModel
from .robotiq_emulator import RobotiqEmulator
from .sensor import SimTactileSensor
from .tactile import TactileRenderer
from .variation import RunVariation
from .world import World

SIM_MODEL = "2F-85"
SIM_SENSOR_SERIALS = ("SIM1-0001", "SIM2-0002")
SIM_MIN_OPENING_MM = 2.0
"""The simulated fingers' safe minimum: the two gels would touch below it."""


@dataclass(frozen=True)
class SimHandles:
    """What a test reaches into to inject faults: the world, the emulated grippers, the simulated sensors."""

    world: World
    emulators: tuple[RobotiqEmulator, RobotiqEmulator]
    sensors: tuple[SimTactileSensor, SimTactileSensor]


SIM_LINK_TIMEOUT_S = 0.5
"""Reply timeout of the emulated link. The emulators are threads of this process on a shared CPU: under load
(training, parallel evaluation runs) a reply can wait 100 ms for its thread, which is starvation, not a lost
frame; at the driver's 50 ms default the simulated rig reported link failures no RS-485 link would have."""


def sim_limits() -> GripperLimits:
    """Limits of the simulated grippers: the 2F-85's full stroke and speed, down to the gels' safe minimum."""
    return replace(default_limits(SIM_MODEL), min_opening_mm=SIM_MIN_OPENING_MM, max_speed_mm_s=150.0)


def build_sim_rig(
    object_name: str = "foam_block",
    *,
    realtime: bool = False,
    clock: Clock | None = None,
    seed: int = 0,
    safe_state: SafeState = SafeState.HOLD,
    limits: GripperLimits | tuple[GripperLimits, GripperLimits] | None = None,
    variation: RunVariation | None = None,
) -> Rig:
    """Assemble the simulated rig around the named catalog object, grippers activated; the caller must `close()` it.

    With a `variation` (`gripkit.sim.variation.draw_variation`) the world holds that run's object and gel and the
    sensors take that run's appearance; `seed` still drives the world's slip jitter."""
    obj = get_object(object_name)
    gel = None
    if variation is not None:
        if variation.obj.name != obj.name:
            raise UsageError(f"the variation is of {variation.obj.name}, not of {obj.name}")
        obj, gel = variation.obj, variation.gel
    per_agent = limits if isinstance(limits, tuple) else (limits or sim_limits(),) * 2
    clock = clock or (RealClock() if realtime else SimClock())
    world = World(None if obj.is_empty else obj, clock, seed=seed, gel=gel)
    emulators: list[RobotiqEmulator] = []
    grippers: list[RobotiqGripper] = []
    sensors: list[SimTactileSensor] = []
    try:
        for agent in (1, 2):
            model = GripperModel(SIM_MODEL, clock, load=world.jaw(agent))
            world.attach_opening(agent, model.opening_mm)
            emulator = RobotiqEmulator(model)
            host, port = emulator.serve_tcp()
            emulators.append(emulator)
            grippers.append(
                RobotiqGripper.open_tcp(
                    host, port, model=SIM_MODEL, name=f"agent {agent} gripper", limits=per_agent[agent - 1],
                    clock=clock, serial=f"SIM-GRIPPER-{agent}", timeout_s=SIM_LINK_TIMEOUT_S,
                )
            )
            grippers[-1].activate()
            serial = SIM_SENSOR_SERIALS[agent - 1]
            look = None if variation is None else variation.sensor_seeds[agent - 1]
            renderer = TactileRenderer(serial, seed=look, gel=world.gel)
            sensor = SimTactileSensor(serial, world, agent, clock, renderer=renderer)
            sensor.start()
            sensors.append(sensor)
    except BaseException:
        for release in (*(d.close for d in (*sensors, *grippers)), *(e.stop for e in emulators)):
            release()
        raise
    return Rig(
        grippers=(grippers[0], grippers[1]),
        sensors=(sensors[0], sensors[1]),
        clock=clock,
        safe_state=safe_state,
        simulated=True,
        ground_truth=lambda: world.state().to_json(),
        on_close=[emulator.stop for emulator in emulators],
        simulation=SimHandles(world, (emulators[0], emulators[1]), (sensors[0], sensors[1])),
    )
