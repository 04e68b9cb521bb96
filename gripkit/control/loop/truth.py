"""The simulated world's ground truth, observed each tick for the log and the report, never for control.

Wired only when the command layer passes the simulated world's state in (`gripkit.rig.ground_truth_of`); on
hardware slip, damage and drops are not observable and there is no observer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

GroundTruth = Callable[[], dict[str, Any]]
"""Reads the simulated world's state as `World.state().to_json()` gives it."""

_AGENT_KEYS = ("in_contact", "normal_force_n", "slipping", "slip_mm", "damaged")


@dataclass(frozen=True)
class GroundTruthReport:
    """What only the simulated rig knows, for the report: slip, damage, drops and forces."""

    slip_mm: tuple[float, float]
    slip_during_hold_mm: tuple[float, float] | None
    max_force_n: tuple[float, float]
    damaged: bool
    dropped: bool
    object_name: str


def truth_json(truth: dict[str, Any]) -> dict[str, Any]:
    """The part of the world's state a tick logs."""
    return {
        "held": truth["held"],
        "dropped": truth["dropped"],
        "damaged": truth["damaged"],
        "agents": [{k: a[k] for k in _AGENT_KEYS} for a in truth["agents"]],
    }


class TruthObserver:
    """Reads the world's state once a tick and keeps what the report needs: maxima, drops, damage, and the
    slip at the start of the hold."""

    def __init__(self, ground_truth: GroundTruth) -> None:
        self._ground_truth = ground_truth
        self.last: dict[str, Any] | None = None
        self._at_hold: dict[str, Any] | None = None
        self._max_force_n = [0.0, 0.0]
        self._dropped = False
        self._damaged = False

    def observe(self) -> dict[str, Any]:
        """This tick's truth, as logged."""
        truth = truth_json(self._ground_truth())
        self.last = truth
        self._dropped = self._dropped or truth["dropped"]
        self._damaged = self._damaged or truth["damaged"]
        for i, agent in enumerate(truth["agents"]):
            self._max_force_n[i] = max(self._max_force_n[i], agent["normal_force_n"])
        return truth

    def mark_hold(self) -> None:
        """The hold begins: slip during the hold counts from the last observation."""
        self._at_hold = self.last

    def report(self) -> GroundTruthReport | None:
        """None before the first observation."""
        last = self.last
        if last is None:
            return None
        slip = tuple(a["slip_mm"] for a in last["agents"])
        during = None
        if self._at_hold is not None:
            pairs = zip(last["agents"], self._at_hold["agents"], strict=True)
            during = tuple(a["slip_mm"] - b["slip_mm"] for a, b in pairs)
        world = self._ground_truth()
        return GroundTruthReport(
            slip_mm=(slip[0], slip[1]),
            slip_during_hold_mm=None if during is None else (during[0], during[1]),
            max_force_n=(self._max_force_n[0], self._max_force_n[1]),
            damaged=self._damaged,
            dropped=self._dropped,
            object_name=str(world.get("object_name", "")),
        )

