"""The simulated rig: one world, two emulated Robotiq grippers the real driver talks to, two simulated sensors.

The grippers are the production `RobotiqGripper` speaking Modbus RTU over loopback TCP to emulated slaves
whose fingers move in the shared `World`; the sensors render that world's contact state. With the default
free-running `SimClock` the rig runs faster than real time; `realtime=True` paces the same simulated run to the
wall clock (`PacedClock`), so the two modes give the same run.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gripkit.clock import Clock, PacedClock, SimClock
from gripkit.drivers.agents import AGENTS, agent_index, gripper_name
from gripkit.drivers.base import GripperLimits, Rig, SafeState
from gripkit.drivers.robotiq.codec import default_limits
from gripkit.drivers.robotiq.driver import RobotiqGripper, TcpAddress
from gripkit.errors import UsageError
from gripkit.sim.catalog import get_object
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.tactile import TactileRenderer
from gripkit.sim.variation import RunVariation
from gripkit.sim.world import World

if TYPE_CHECKING:
    from gripkit.control.loop.truth import WorldTruth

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


@dataclass(kw_only=True)
class SimulatedRig(Rig):
    """The production `Rig` plus what only a simulation has: the world (its ground truth, putting the object
    back), the emulators to stop on close, and the handles tests inject faults through.

    Collection and control receive it as a `Rig`; the command layer (and `gripkit.rig.assembly`) hands them the
    world's hooks explicitly."""

    simulation: SimHandles

    def ground_truth(self) -> WorldTruth:
        """The world's truth now, typed as the closed loop reads it: slip, damage, drops and forces, for the log
        and the report, never for control."""
        from gripkit.control.loop.truth import AgentTruth, WorldTruth  # the loop's type; the rig itself runs without it

        state = self.simulation.world.state()
        first, second = (AgentTruth(in_contact=c.in_contact, normal_force_n=c.normal_force_n, slipping=c.slipping,
                                    slip_mm=c.slip_mm, damaged=c.damaged) for c in state.agents)
        return WorldTruth(agents=(first, second), held=state.held, dropped=state.dropped, damaged=state.damaged,
                          object_name=state.object_name)

    def place_object(self) -> None:
        """Put the object back between the open fingers, as the operator does before each grasp."""
        self.simulation.world.reset()

    def close(self) -> None:
        """Release the devices, then stop the emulators they talked to."""
        super().close()
        for emulator in self.simulation.emulators:
            try:
                emulator.stop()
            except Exception:  # noqa: BLE001 - closing must reach every emulator
                pass

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "simulated": True}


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
    frame_latency_s: float = 0.0,
    catalog_path: str | Path | None = None,
) -> SimulatedRig:
    """Assemble the simulated rig around the named catalog object, grippers activated (`with build_sim_rig(...) as
    rig:` closes it).

    With a `variation` (`gripkit.sim.variation.draw_variation`) the world holds that run's object and gel and the
    sensors take that run's appearance; `seed` still drives the world's slip jitter. `frame_latency_s`: how long
    after exposure each sensor's frame reaches the controller (0: at once). `catalog_path`: a lab's own objects
    beside the packaged ones (`gripkit.sim.catalog.catalog_for`)."""
    obj = get_object(object_name, catalog_path)
    gel = None
    if variation is not None:
        if variation.obj.name != obj.name:
            raise UsageError(f"the variation is of {variation.obj.name}, not of {obj.name}")
        obj, gel = variation.obj, variation.gel
    per_agent = limits if isinstance(limits, tuple) else (limits or sim_limits(),) * 2
    clock = clock or (PacedClock() if realtime else SimClock())
    world = World(None if obj.is_empty else obj, clock, seed=seed, gel=gel)
    emulators: list[RobotiqEmulator] = []
    grippers: list[RobotiqGripper] = []
    sensors: list[SimTactileSensor] = []
    try:
        for agent in AGENTS:
            index = agent_index(agent)
            model = GripperModel(SIM_MODEL, clock, load=world.jaw(agent))
            world.attach_opening(agent, model.opening_mm)
            emulator = RobotiqEmulator(model)
            emulators.append(emulator)
            grippers.append(
                RobotiqGripper.connect(
                    TcpAddress(*emulator.serve_tcp()), model=SIM_MODEL, name=gripper_name(agent),
                    limits=per_agent[index], clock=clock, serial=f"SIM-GRIPPER-{agent}", timeout_s=SIM_LINK_TIMEOUT_S,
                )
            )
            grippers[-1].activate()
            serial = SIM_SENSOR_SERIALS[index]
            look = None if variation is None else variation.sensor_seeds[index]
            renderer = TactileRenderer(serial, seed=look, gel=world.gel)
            sensor = SimTactileSensor(serial, world, agent, clock, renderer=renderer, latency_s=frame_latency_s)
            sensor.start()
            sensors.append(sensor)
    except BaseException:
        for release in (*(d.close for d in (*sensors, *grippers)), *(e.stop for e in emulators)):
            release()
        raise
    return SimulatedRig(
        grippers=(grippers[0], grippers[1]),
        sensors=(sensors[0], sensors[1]),
        clock=clock,
        safe_state=safe_state,
        simulation=SimHandles(world, (emulators[0], emulators[1]), (sensors[0], sensors[1])),
    )
