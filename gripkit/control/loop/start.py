"""The start phase: open both grippers to the start width, check nothing is squeezed there, and take each
sensor's no-contact reference."""

from __future__ import annotations

import numpy as np

from gripkit.control.loop.judge import reports_contact
from gripkit.control.loop.moves import speed_over_mm_s
from gripkit.drivers.base import GripperStatus, Rig
from gripkit.errors import UsageError

REFERENCE_FRAMES = 10
START_TIMEOUT_MARGIN_S = 2.0


def open_to_start(
    rig: Rig, starts_mm: tuple[float, float], force_pct: float | None
) -> tuple[list[GripperStatus], list[np.ndarray]]:
    """Each gripper's status at its start width (reached at the rig's safe speed) and each sensor's reference;
    a gripper that stops on something before its start width is refused."""
    speeds = []
    for gripper, width in zip(rig.grippers, starts_mm, strict=True):
        speed = speed_over_mm_s(gripper, rig.safe_speed_mm_s, 1.0)  # the rig's safe speed, within limits
        gripper.move(width, speed_mm_s=speed, force_pct=force_pct)
        speeds.append(speed)
    statuses = []
    for gripper, width, speed in zip(rig.grippers, starts_mm, speeds, strict=True):
        travel_s = gripper.limits.max_opening_mm / speed
        status = gripper.wait_motion(travel_s + START_TIMEOUT_MARGIN_S)
        if reports_contact(status):
            raise UsageError(
                f"{gripper.name} touches something at the start width {width:g} mm "
                f"(stopped at {status.opening_mm:.1f} mm); start wider (start_width_mm)", settings=("start_width_mm",)
            )
        statuses.append(status)
    return statuses, [sensor.capture_reference(REFERENCE_FRAMES) for sensor in rig.sensors]
