"""The simulated world's ground truth, observed each tick for the log and the report, never for control.

The simulated rig fills a `WorldTruth` from its world's state (`gripkit.sim.rig.SimulatedRig.ground_truth`), and
the command layer hands that reader to the loop (`gripkit.rig.assembly.ground_truth_of`): control never imports the
simulation. On hardware slip, damage and drops are not observable and there is no observer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class AgentTruth:
    """One gripper's contact with the object, as only the simulated world knows it."""

    in_contact: bool
    normal_force_n: float
    slipping: bool
    """Gross slip: the whole contact slides."""
    slip_mm: float
    """Slip accumulated at this gripper since the object was placed."""
    damaged: bool
    """This gripper's force has exceeded the object's damage force (latched)."""


@dataclass(frozen=True)
class WorldTruth:
    """The simulated world at one instant: what the loop logs and reports; `agents[0]` is agent 1."""

    agents: tuple[AgentTruth, AgentTruth]
    held: bool
    """The grippers carry the object's weight."""
    dropped: bool
    damaged: bool
    object_name: str

    def to_json(self) -> dict[str, Any]:
        """The part a tick logs (`TickRecord.truth`)."""
        return {"held": self.held, "dropped": self.dropped, "damaged": self.damaged,
                "agents": [asdict(agent) for agent in self.agents]}


GroundTruth = Callable[[], WorldTruth]
"""Reads the simulated world's truth now."""


@dataclass(frozen=True)
class GroundTruthReport:
    """What only the simulated rig knows, for the report: slip, damage, drops and forces."""

    slip_mm: tuple[float, float]
    slip_during_hold_mm: tuple[float, float] | None
    max_force_n: tuple[float, float]
    damaged: bool
    dropped: bool
    object_name: str


class TruthObserver:
    """Reads the world's truth once a tick and keeps what the report needs: maxima, drops, damage, and the
    slip at the start of the hold."""

    def __init__(self, ground_truth: GroundTruth) -> None:
        self._ground_truth = ground_truth
        self.last: WorldTruth | None = None
        self._at_hold: WorldTruth | None = None
        self._max_force_n = [0.0, 0.0]
        self._dropped = False
        self._damaged = False

    def observe(self) -> dict[str, Any]:
        """This tick's truth, as logged."""
        truth = self._ground_truth()
        self.last = truth
        self._dropped = self._dropped or truth.dropped
        self._damaged = self._damaged or truth.damaged
        for i, agent in enumerate(truth.agents):
            self._max_force_n[i] = max(self._max_force_n[i], agent.normal_force_n)
        return truth.to_json()

    def mark_hold(self) -> None:
        """The hold begins: slip during the hold counts from the last observation."""
        self._at_hold = self.last

    def report(self) -> GroundTruthReport | None:
        """None before the first observation."""
        last = self.last
        if last is None:
            return None
        first, second = (a.slip_mm for a in last.agents)
        during = None
        if self._at_hold is not None:
            held_at = self._at_hold.agents
            during = (first - held_at[0].slip_mm, second - held_at[1].slip_mm)
        return GroundTruthReport(
            slip_mm=(first, second),
            slip_during_hold_mm=during,
            max_force_n=(self._max_force_n[0], self._max_force_n[1]),
            damaged=self._damaged,
            dropped=self._dropped,
            object_name=last.object_name,
        )
