"""The public LeTac-MPC dataset's layout, read without changing it: material folders, trial folders, frames and
their openings, and the labels (`labels.json`, or the original per-material `.npy` pickled dicts, read by
`gripkit.collect.letac.pickle_safe`, never unpickled).

    SRC/<material>/tr_<t>_dp_<k>_<name>_x_<x>_y_<y>_gp_<start opening mm>/gp_<opening mm>_frame<NNNNNN>.jpg
    SRC/labels.json        {material: {trial: target opening mm or null}}, or
    SRC/<material>.npy     {trial: target opening mm} (a pickled dict, as the authors saved it)

`gripkit.collect.letac.importer` turns what this module finds into a one-sensor gripkit dataset.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gripkit.collect.letac.pickle_safe import read_npy_labels
from gripkit.errors import DataError
from gripkit.files.safe_read import MIB, FileKind, read_json

LABELS_FILE = "labels.json"
LABELS_KIND = FileKind("a LeTac labels file", 16 * MIB, DataError)
"""A label per trial: the whole LeTac-MPC dataset's fit in a few kB."""
_NUMBER = r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
FOLDER = re.compile(
    rf"^tr_(?P<trial>\d+)_dp_(?P<dp>\d+)_(?P<name>.+?)_x_(?P<x>{_NUMBER})_y_(?P<y>{_NUMBER})_gp_(?P<gp>{_NUMBER})$"
)
FRAME = re.compile(rf"^gp_(?P<gp>{_NUMBER})_frame(?P<number>\d+)\.jpe?g$", re.IGNORECASE)
LAYOUT = "<material>/tr_<t>_dp_<k>_<name>_x_<x>_y_<y>_gp_<mm>/gp_<mm>_frame<N>.jpg"


@dataclass(frozen=True)
class SourceFrame:
    """One JPEG: its file and the gripper opening its name carries."""

    path: Path
    number: int
    opening_mm: float


@dataclass(frozen=True)
class SourceFolder:
    """One `tr_<t>_dp_<k>_...` folder: a step of one trial, its frames in order."""

    path: Path
    trial: int
    dp: int
    name: str
    x: float
    y: float
    """The grasp offsets on the block, as the folder name gives them (the source states no unit)."""
    start_opening_mm: float
    frames: tuple[SourceFrame, ...]

    def describe(self) -> dict[str, Any]:
        return {"name": self.path.name, "dp": self.dp, "object": self.name, "x": self.x, "y": self.y,
                "start_opening_mm": self.start_opening_mm}


@dataclass(frozen=True)
class SourceTrial:
    """A trial of one material: its folders by dp, and its label (None: the source has none)."""

    material: str
    trial: int
    folders: tuple[SourceFolder, ...]
    label_mm: float | None


@dataclass(frozen=True)
class LetacSource:
    """Everything found under SRC, trials ordered by (material, trial number)."""

    root: Path
    trials: tuple[SourceTrial, ...]
    labels_from: str
    """Which file(s) the labels came from: "labels.json", "<material>.npy, ...", or "none"."""


def scan_letac(root: Path) -> LetacSource:
    """Read the layout under `root`; anything that is not the layout is a `DataError` naming it."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such folder (expected the LeTac-MPC dataset folder)")
    materials: dict[str, list[SourceFolder]] = {}
    try:
        entries = sorted(root.iterdir())
    except OSError as exc:
        raise DataError(f"{root}: cannot list ({exc.strerror or exc})") from None
    for entry in entries:
        if entry.is_dir() and not entry.name.startswith("."):
            folders = _scan_material(entry)
            if folders:
                materials[entry.name] = folders
    if not materials:
        raise DataError(f"{root}: not the LeTac-MPC layout (no {LAYOUT} folders)")
    labels, labels_from = _read_labels(root, sorted(materials))
    trials = []
    for material in sorted(materials):
        by_trial: dict[int, list[SourceFolder]] = {}
        for folder in materials[material]:
            by_trial.setdefault(folder.trial, []).append(folder)
        for number in sorted(by_trial):
            folders = sorted(by_trial[number], key=lambda f: f.dp)
            dps = [f.dp for f in folders]
            if len(set(dps)) != len(dps):
                twice = next(d for d in dps if dps.count(d) > 1)
                raise DataError(f"{root / material}: trial {number} has two tr_{number}_dp_{twice}_… folders")
            trials.append(SourceTrial(material, number, tuple(folders), labels.get(material, {}).get(number)))
    return LetacSource(root, tuple(trials), labels_from)


def _scan_material(path: Path) -> list[SourceFolder]:
    """The trial folders of one material folder (none: it is not a material folder)."""
    children = sorted(e for e in path.iterdir() if not e.name.startswith("."))
    matches = [(e, FOLDER.match(e.name) if e.is_dir() else None) for e in children]
    if not any(m for _, m in matches):
        return []
    folders = []
    for entry, match in matches:
        if match is None:  # never dropped silently: a stray file or folder stops the import
            raise DataError(f"{entry}: not a LeTac-MPC trial folder (expected {LAYOUT.split('/')[1]})")
        folders.append(
            SourceFolder(
                path=entry, trial=int(match["trial"]), dp=int(match["dp"]), name=match["name"],
                x=float(match["x"]), y=float(match["y"]), start_opening_mm=float(match["gp"]),
                frames=_scan_frames(entry),
            )
        )
    return folders


def _scan_frames(folder: Path) -> tuple[SourceFrame, ...]:
    frames = []
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith("."):
            continue
        match = FRAME.match(entry.name)
        if match is None or not entry.is_file():
            raise DataError(f"{entry}: not a LeTac-MPC frame (expected gp_<opening mm>_frame<N>.jpg)")
        opening = float(match["gp"])
        if not math.isfinite(opening) or opening <= 0:
            raise DataError(f"{entry}: opening {match['gp']} mm in the name is not a gripper opening")
        frames.append(SourceFrame(entry, int(match["number"]), opening))
    frames.sort(key=lambda f: f.number)
    numbers = [f.number for f in frames]
    if not frames:
        raise DataError(f"{folder}: no frames (gp_<opening mm>_frame<N>.jpg)")
    if len(set(numbers)) != len(numbers):
        raise DataError(f"{folder}: two frames share the number {next(n for n in numbers if numbers.count(n) > 1)}")
    return tuple(frames)


def _read_labels(root: Path, materials: list[str]) -> tuple[dict[str, dict[int, float | None]], str]:
    """labels.json if there is one, else each material's `.npy`; a material with neither has no labels."""
    path = root / LABELS_FILE
    if path.exists():
        return _labels_json(path), LABELS_FILE
    labels, used = {}, []
    for material in materials:
        npy = root / f"{material}.npy"
        if npy.exists():
            labels[material] = {trial: _opening(value, npy, trial) for trial, value in read_npy_labels(npy).items()}
            used.append(npy.name)
    return labels, ", ".join(used) or "none"


def _labels_json(path: Path) -> dict[str, dict[int, float | None]]:
    try:
        data = read_json(path, LABELS_KIND)  # bounded: a FIFO, /dev/zero or a deep nest refused
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text file") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: broken JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: must map each material to {{trial: opening mm}}, got {type(data).__name__}")
    labels: dict[str, dict[int, float | None]] = {}
    for material, trials in data.items():
        if not isinstance(trials, dict):
            raise DataError(f"{path}: {material} must map trial numbers to openings, got {type(trials).__name__}")
        labels[material] = {}
        for key, value in trials.items():
            if not str(key).isdigit():
                raise DataError(f"{path}: {material}: key {key!r} is not a trial number")
            labels[material][int(key)] = _opening(value, path, f"{material}.{key}")
    return labels


def _opening(value: Any, path: Path, where: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise DataError(f"{path}: {where}: {value!r} is not an opening in mm (a positive number or null)")
    return float(value)
