"""`devices --snapshot`: one frame per sensor, saved under its serial with the serial and agent number written on
it, so that whoever wires the rig can press a gel and see which sensor a rig file calls agent 1."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gripkit.errors import UsageError


@dataclass(frozen=True)
class Snapshot:
    serial: str
    agent: int | None
    """The sensor's agent in the rig file (or the simulated rig); None for a sensor no rig file names."""
    image: np.ndarray


def snapshot_path(folder: Path, serial: str) -> Path:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in serial)
    return folder / f"{safe}.png"


def check_snapshot_folder(folder: Path, serials: Sequence[str]) -> None:
    """Before any sensor is read: the folder exists and none of the files would replace one already there."""
    if not folder.is_dir():
        raise UsageError(f"the snapshot folder {folder}: no such folder (gripkit does not create it)",
                         settings=("the snapshot folder",))
    for serial in serials:
        path = snapshot_path(folder, serial)
        if path.exists() or path.is_symlink():
            raise UsageError(f"the snapshot folder: {path} already exists; remove it or choose another folder",
                             settings=("the snapshot folder",))


def label_text(snapshot: Snapshot) -> str:
    who = f"agent {snapshot.agent}" if snapshot.agent is not None else "in no rig file"
    return f"{who} - sensor {snapshot.serial}"


def labelled(snapshot: Snapshot) -> np.ndarray:
    """The frame with its label on a dark band along the top (RGB in, RGB out)."""
    import cv2

    image = np.ascontiguousarray(snapshot.image.copy())
    height, width = image.shape[:2]
    scale = max(0.4, width / 640)
    band = int(28 * scale)
    image[:band] = (image[:band] * 0.3).astype(image.dtype)
    cv2.putText(image, label_text(snapshot), (int(6 * scale), int(20 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale,
                (255, 255, 255), max(1, round(scale)), cv2.LINE_AA)
    return image


def save_snapshot(folder: Path, snapshot: Snapshot) -> Path:
    """Write the labelled PNG; never replaces a file (one made meanwhile is refused too)."""
    import cv2

    path = snapshot_path(folder, snapshot.serial)
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(labelled(snapshot), cv2.COLOR_RGB2BGR))
    if not ok:
        raise UsageError(f"the snapshot folder: cannot encode the frame of sensor {snapshot.serial}",
                         settings=("the snapshot folder",))
    try:
        with open(path, "xb") as handle:
            handle.write(encoded.tobytes())
    except FileExistsError:
        raise UsageError(f"the snapshot folder: {path} already exists; remove it or choose another folder",
                         settings=("the snapshot folder",)) from None
    return path
