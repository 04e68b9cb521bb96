"""What a run is asked to do (`LoopSettings`), its defaults, and the checks of it against the rig's limits."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gripkit.control.defaults import (
    APPROACH_SPEED,
    BASELINE_RATE_HZ,
    DEFAULT_APPROACH_SPEED_MM_S,
    DEFAULT_GRASP_TIMEOUT_S,
    DEFAULT_HOLD_S,
    GRASP_TIMEOUT,
    HOLD,
    LOOP_RATE,
)
from gripkit.control.loop.judge import GraspCriteria
from gripkit.drivers.base import Rig
from gripkit.errors import LimitError, UsageError
from gripkit.params import check_group, field_of, param

__all__ = [  # the defaults' home is `gripkit.control.defaults`; the loop's callers find them here too
    "BASELINE_RATE_HZ", "DEFAULT_APPROACH_SPEED_MM_S", "DEFAULT_GRASP_TIMEOUT_S", "DEFAULT_HOLD_S", "FRAME_TIMEOUT_S",
    "LoopSettings", "check_force", "start_widths_mm",
]

FRAME_TIMEOUT_S = 0.25
"""A sensor that delivers no fresh frame for this long has stalled (about 6 frames of a Mini)."""
PLAN_BOX_MM = (3.0, 1.0)
"""The safety net around each gripper's first-touch opening: a learned plan may close at most the first this far
past it and open at most the second beyond it (design choice, not a physical constant: 3 mm past first touch
squeezes a 2-4 N/mm fruit with 6-12 N, about its bruising force)."""


@dataclass(frozen=True)
class LoopSettings:
    """One run's settings, checked on construction (those that need the rig: `start_widths_mm`, `check_force`).

    `rate_hz` None runs at 1/controller.dt, and any other rate is refused when the controller is known (the
    weights and the baselines' constants are made for their period). `start_width_mm` None starts at each
    gripper's maximum opening; `approach_speed_mm_s` 0 skips the approach; `overrun_margin_s` None allows one
    period (of the phase's ticks); `force_pct` None leaves each gripper's force setting alone.
    """

    rate_hz: float | None = field_of(LOOP_RATE)
    duration_s: float = field_of(HOLD)
    """The hold: how long a stable grasp must last."""
    start_width_mm: float | None = param(None, "Both grippers start at this opening (default: each one's maximum; "
                                         "checked against its limits).", unit="mm", optional=True)
    approach_speed_mm_s: float = field_of(APPROACH_SPEED)
    grasp_timeout_s: float = field_of(GRASP_TIMEOUT)
    force_pct: float | None = param(None, "Grip force (default: each gripper's own setting; checked against its "
                                    "limit).", unit="%", low=0, high=100, optional=True)
    overrun_margin_s: float | None = None
    """How late a tick may end before the watchdog stops the run (None: one period; inf: never)."""
    frame_timeout_s: float = param(FRAME_TIMEOUT_S, "A sensor with no fresh frame this long has stalled.", unit="s",
                                   low=0, low_open=True)
    criteria: GraspCriteria = field(default_factory=GraspCriteria)
    end_on_contact_loss: bool = True
    """False: a gripper the contact watch sees out of contact does not end the hold. `gripkit evaluate` runs so,
    as the world's truth judges there and the watch only decides the hand-over to the hold."""
    plan_box_mm: tuple[float, float] | None = PLAN_BOX_MM
    """A learned controller's bounded plan stays within (closing, opening) mm of each gripper's first-touch
    opening once the approach found it; None: no box (the plan is bounded by the gripper's limits only)."""

    def __post_init__(self) -> None:
        check_group(self, lambda name: f"loop setting {name}")
        box = self.plan_box_mm
        if box is not None and not (len(box) == 2 and all(math.isfinite(b) and b > 0 for b in box)):
            raise UsageError(f"the plan box must be two positive distances in mm (closing, opening), got {box}")

    @property
    def approaching(self) -> bool:
        return self.approach_speed_mm_s > 0

    def margin_s(self, period_s: float) -> float:
        """How late a tick of this period may end before the watchdog stops the run."""
        return period_s if self.overrun_margin_s is None else float(self.overrun_margin_s)


def start_widths_mm(rig: Rig, start_width_mm: float | None) -> tuple[float, float]:
    """Each gripper's start opening: the one asked for (checked against its limits), else its maximum."""
    widths = []
    for gripper in rig.grippers:
        lim = gripper.limits
        width = lim.max_opening_mm if start_width_mm is None else float(start_width_mm)
        if not (math.isfinite(width) and lim.min_opening_mm <= width <= lim.max_opening_mm):
            raise LimitError(
                f"{gripper.name}: start width {width:g} mm is outside its limits "
                f"{lim.min_opening_mm:g}..{lim.max_opening_mm:g} mm"
            )
        widths.append(width)
    return widths[0], widths[1]


def check_force(rig: Rig, force_pct: float | None) -> None:
    if force_pct is None:
        return
    for gripper in rig.grippers:
        if not (math.isfinite(force_pct) and 0 <= force_pct <= gripper.limits.max_force_pct):
            raise LimitError(
                f"{gripper.name}: force {force_pct:g} % is outside its limit 0..{gripper.limits.max_force_pct:g} %"
            )
