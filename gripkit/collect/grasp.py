"""Confirm that both grippers hold something before a trial records: a forgotten block, a width far outside
the object or the wrong object must not become a complete trial with slippage labels, and neither must a grasp
seen by a dead sensor.

Each sensor's newest frames go through the frame check (`collect.frame_check`) against the no-contact
reference taken just before the grasp: a dark, saturated, frozen or moved view stops the trial whatever the
gripper says (its frames would be recorded as the grasp's). A gripper then counts as holding when its own object
detection says it stopped on something (gOBJ 2 or 1) or when its frame shows contact. The second is needed: at
the hand-measured initial contact width the fingers usually reach their target (gOBJ 3) while touching.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gripkit.dataset.frame_check import CONTACT_MIN_PX, FROZEN_RUN, FrameCheck, FrameChecker, FrameFinding
from gripkit.drivers.base import GripperStatus, ObjectState, Rig, TactileSensor
from gripkit.errors import DeviceError


def confirm_grasp(
    rig: Rig, references: Sequence[np.ndarray], statuses: Sequence[GripperStatus], material: str, width_mm: float,
    *, frame_timeout_s: float,
) -> list[FrameCheck]:
    """Each sensor's frame check after the grasp; a sensor fault, or a gripper with neither a gOBJ stop nor
    contact on its sensor, is a `DeviceError` naming it (the caller keeps the trial as interrupted)."""
    checks = []
    for agent, (sensor, status, reference) in enumerate(zip(rig.sensors, statuses, references, strict=True), 1):
        check = _settled_view(sensor, FrameChecker(reference), frame_timeout_s)
        checks.append(check)
        if check.finding.sensor_fault:
            raise DeviceError(
                f"agent {agent} sensor {sensor.serial}: {check.describe()} (after the grasp at {width_mm:.2f} mm); "
                "nothing of this trial is marked complete"
            )
        stopped = status.object in (ObjectState.CONTACT_CLOSING, ObjectState.CONTACT_OPENING)
        if not stopped and check.finding is not FrameFinding.CONTACT:
            gripper = rig.grippers[agent - 1]
            raise DeviceError(
                f"{gripper.name}: nothing between agent {agent}'s fingers after the grasp at {width_mm:.2f} mm "
                f"(gripper: {status.object.value}; sensor: {check.changed_px} px changed against its reference, "
                f"{CONTACT_MIN_PX} needed): place the {material} object, or check initial_width_mm; nothing of "
                "this trial is marked complete", settings=("initial_width_mm",)
            )
    return checks


def _settled_view(sensor: TactileSensor, checker: FrameChecker, frame_timeout_s: float) -> FrameCheck:
    """The check of the newest frame after the grasp settled, read with the FROZEN_RUN frames after it so that a
    stalled camera is told from one that delivered a frame twice."""
    frame = sensor.read_next(-1, frame_timeout_s)
    checks = []
    for _ in range(FROZEN_RUN):
        after = sensor.read_next(frame.counter, frame_timeout_s)
        checks.append(checker.check(after.image, frame.image))
        frame = after
    live = [c for c in checks if c.finding is not FrameFinding.FROZEN]
    return live[-1] if live else checks[-1]


def shows_contact(image: np.ndarray, reference: np.ndarray) -> bool:
    """The sensor's frame shows an imprint against its no-contact reference (the routine's per-frame test)."""
    return FrameChecker(reference).check(image).finding is FrameFinding.CONTACT
