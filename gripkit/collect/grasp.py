"""Confirm that both grippers hold something before a trial records: a forgotten block, a width far outside
the object or the wrong object must not become a complete trial with slippage labels.

A gripper counts as holding when its own object detection says it stopped on something (gOBJ 2 or 1) or when
its sensor's frame differs visibly from the no-contact reference taken just before the grasp. The second is
needed: at the hand-measured initial contact width the fingers usually reach their target (gOBJ 3) while
touching.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..control.contact_area import contact_area_px
from ..drivers.base import GripperStatus, ObjectState, Rig
from ..errors import DeviceError

GRASP_CHANGE_LEVEL = 8.0
"""A pixel has changed when some channel differs from the reference by more than this (0-255, after the contact
gate's 5×5 blur): about half the closed loop's contact threshold, as a first touch is light."""
GRASP_MIN_PX = 200
"""Changed pixels (at 320×240) that confirm contact. Measured on the simulated rig at the initial widths: the gel
block ≥ 3,400 px, the rigid blocks ≥ 6,700 px, a frame with nothing pressed 0 px."""


def tactile_change_px(image: np.ndarray, reference: np.ndarray) -> int:
    return contact_area_px(image, reference, threshold=GRASP_CHANGE_LEVEL)


def shows_contact(image: np.ndarray, reference: np.ndarray) -> bool:
    """The sensor's frame shows an imprint against its no-contact reference (the routine's per-frame test)."""
    return tactile_change_px(image, reference) >= GRASP_MIN_PX


def confirm_grasp(
    rig: Rig, references: Sequence[np.ndarray], statuses: Sequence[GripperStatus], material: str, width_mm: float,
    *, frame_timeout_s: float,
) -> list[int]:
    """Each gripper's tactile change (px); a gripper with neither a gOBJ stop nor a visible change is a
    `DeviceError` naming it (the caller keeps the trial as interrupted)."""
    changes = []
    for agent, (sensor, status, reference) in enumerate(zip(rig.sensors, statuses, references, strict=True), 1):
        frame = sensor.read_next(-1, frame_timeout_s)  # the newest: taken after the grasp settled
        changed = tactile_change_px(frame.image, reference)
        changes.append(changed)
        stopped = status.object in (ObjectState.CONTACT_CLOSING, ObjectState.CONTACT_OPENING)
        if not stopped and changed < GRASP_MIN_PX:
            gripper = rig.grippers[agent - 1]
            raise DeviceError(
                f"{gripper.name}: nothing between agent {agent}'s fingers after the grasp at {width_mm:.2f} mm "
                f"(gripper: {status.object.value}; sensor: {changed} px changed against its reference, "
                f"{GRASP_MIN_PX} needed): place the {material} object, or check --initial-width; nothing of "
                "this trial is marked complete"
            )
    return changes
