"""What a tick may send a gripper: openings inside its limits and one period's travel, speeds it can run at.

Whatever a controller or the approach ramp asks for, `clamp_command_mm` has the last word.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gripkit.drivers.base import Gripper, GripperStatus
from gripkit.errors import GripperFault, LimitError


@dataclass(frozen=True)
class Moves:
    """What one tick asked for and sent, per gripper in agent order (the tick record's fields of the same
    names), and each gripper's status after it."""

    openings_mm: list[float]
    velocities_mm_s: list[float]
    targets_mm: list[float | None]
    commands_mm: list[float | None]
    speeds_mm_s: list[float | None]
    statuses: list[GripperStatus]
    events: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    """Events of this tick (name, fields), logged after its record."""


def clamp_command_mm(gripper: Gripper, target_mm: float, measured_mm: float, period_s: float) -> float:
    """The opening to command for a target: inside the gripper's limits and within one period's travel at its
    speed limit from the opening it reported last. A non-finite target raises `LimitError`."""
    if not math.isfinite(target_mm):
        raise LimitError(f"{gripper.name}: the controller asked for a non-finite opening ({target_mm})")
    reach = gripper.limits.max_speed_mm_s * period_s
    nearby = min(max(target_mm, measured_mm - reach), measured_mm + reach)
    return gripper.limits.clamp_opening(nearby)


def speed_over_mm_s(gripper: Gripper, distance_mm: float, period_s: float) -> float:
    """The speed that covers `distance_mm` in one period, inside what the gripper can and may do."""
    floor = gripper.min_speed_mm_s if gripper.min_speed_mm_s > 0 else 0.01 * gripper.limits.max_speed_mm_s
    return min(max(distance_mm / period_s, floor), gripper.limits.max_speed_mm_s)


def move_call(
    gripper: Gripper, opening_mm: float, speed_mm_s: float, force_pct: float | None
) -> Callable[[], GripperStatus]:
    """One gripper's move of a tick, to be sent beside the other's (`BothGrippers.run`)."""
    return lambda: gripper.move(opening_mm, speed_mm_s=speed_mm_s, force_pct=force_pct)


def unfaulted(gripper: Gripper, status: GripperStatus) -> GripperStatus:
    """A status read outside `move()` (which raises on its own): a major fault stops the run as one would."""
    if status.fault_major:
        raise GripperFault(f"{gripper.name}: fault 0x{status.fault:02X} ({status.fault_text})", status.fault)
    return status
