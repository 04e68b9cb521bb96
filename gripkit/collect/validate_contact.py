"""A complete sub-trial whose frames show no contact on a gripper was recorded with nothing held: a forgotten
block, a wrong width, a dropped object. Its labels would teach a controller that empty fingers slip.

A gripper shows contact in a sub-trial when its gOBJ reported a stop on something, or when one of the first
frames (both grippers are still at the grasp) differs from its trial's no-contact reference by the collection's
own grasp-check threshold (`collect.grasp`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from .dataset.png import load_png
from .grasp import GRASP_MIN_PX, tactile_change_px
from .protocol import EMPTY_MATERIAL, load_materials

FIRST_FRAMES = 3
"""Frames of each sub-trial looked at: the grasp is at its firmest before the active gripper opens."""
CONTACT_STATES = ("contact_closing", "contact_opening")


def unconfirmed_materials() -> set[str]:
    """Materials whose preset turns the grasp check off (nothing can confirm them): a note, not a problem."""
    try:
        return {name for name, preset in load_materials().items() if not preset.grasp_check}
    except Exception:  # noqa: BLE001 - the built-in presets always load; validate must not fail on them
        return set()


def contact_findings(trial_dir: Path, trial: dict[str, Any]) -> Iterator[tuple[Path, int, int]]:
    """(sub-trial folder, agent, largest change in px) for every agent of a complete sub-trial that shows no
    contact. Files that are missing or broken are skipped: the other checks report them."""
    if trial.get("status") != "complete" or trial.get("material") == EMPTY_MATERIAL:
        return
    names, entries = trial.get("reference_images"), trial.get("sub_trials")
    if not isinstance(names, list) or not isinstance(entries, list):  # hand-edited: the other checks report it
        return
    references = []
    for name in names:
        image = _image(trial_dir / str(name))
        if image is None:
            return
        references.append(image)
    for entry in entries:
        if not isinstance(entry, dict) or entry.get("status") != "complete":
            continue
        folder = trial_dir / str(entry.get("folder"))
        try:
            frames = json.loads((folder / "frames.json").read_text(encoding="utf-8"))["frames"][:FIRST_FRAMES]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if not isinstance(frames, list):
            continue
        for agent, reference in enumerate(references, start=1):
            yield from _agent_finding(folder, frames, agent, reference)


def _agent_finding(folder: Path, frames: list[Any], agent: int, reference: Any) -> Iterator[tuple[Path, int, int]]:
    largest = 0
    for frame in frames:
        try:
            if frame["object"][agent - 1] in CONTACT_STATES:
                return
            image = _image(folder / str(frame["files"][agent - 1]))
        except (KeyError, IndexError, TypeError):
            return
        if image is None:
            return
        largest = max(largest, tactile_change_px(image, reference))
        if largest >= GRASP_MIN_PX:
            return
    if frames:
        yield folder, agent, largest


def _image(path: Path) -> np.ndarray | None:
    """The RGB image, read by the dataset's bounded decoder; None if it is missing or broken (reported elsewhere)."""
    try:
        return load_png(path)
    except DataError:
        return None
