"""The controllers' common interface: one step per tick from frames, openings and velocities to a target opening
per gripper, with the input checks and the final clamp every controller shares."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from gripkit.drivers.base import GripperLimits
from gripkit.errors import UsageError


@runtime_checkable
class OpeningController(Protocol):
    """What the closed loop runs: one step per tick, a target opening per gripper (agent order)."""

    name: str
    dt: float
    last_plan_mm: np.ndarray | None
    """Predicted openings (grippers, N) of the last step, or None for a controller without a plan."""

    def step(
        self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray
    ) -> np.ndarray:
        """Frames (RGB), current openings (mm) and velocities (mm/s) per gripper → target openings (mm)."""
        ...


def per_gripper(values: Any, grippers: int, what: str) -> np.ndarray:
    """One finite number per gripper as a flat array; a wrong count or a NaN is refused before anything plans."""
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (grippers,):
        raise UsageError(f"controller step needs {grippers} {what}, got shape {np.shape(values)}")
    if not np.isfinite(arr).all():
        raise UsageError(f"controller step got non-finite {what}: {arr.tolist()}")
    return arr


def clamp_targets(targets: np.ndarray, limits: Sequence[GripperLimits] | None) -> np.ndarray:
    """Each target inside its gripper's opening limits (unchanged without limits: replay's unclamped plan)."""
    if limits is None:
        return targets
    return np.array([lim.clamp_opening(float(t)) for t, lim in zip(targets, limits, strict=True)])


def check_limits(limits: Sequence[GripperLimits] | None, grippers: int) -> tuple[GripperLimits, ...] | None:
    """The limits as a tuple, one per gripper, or None for none."""
    if limits is None:
        return None
    limits = tuple(limits)
    if len(limits) != grippers:
        raise UsageError(f"{len(limits)} gripper limits given for {grippers} grippers")
    return limits


def start_near_mm(width_mm: float, clearance_mm: float, limits: Sequence[GripperLimits]) -> float:
    """The opening every gripper starts from close to an object, as the paper's controllers start: the object's
    width plus a clearance, no wider than the narrowest stroke and no closer than the highest safe minimum."""
    widest = min(lim.max_opening_mm for lim in limits)
    closest = max(lim.min_opening_mm for lim in limits)
    return max(min(width_mm + clearance_mm, widest), closest)
