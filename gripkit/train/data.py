"""Training data: complete sub-trials of dataset folders and `.h5` packs, with their frames' inputs and targets.

One sample is one frame index of one sub-trial: every agent's image of that frame, both grippers' measured
openings, the command velocity (`gripkit.control.feedback`, the quantity the closed loop feeds) and the
terminal targets the dataset's label rule gives (`SubTrial.targets_mm`). The agents' images stay together
from the file to the batch: there are never two streams to shuffle apart (the public code's defect).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.control.feedback import command_velocity_mm_s
from gripkit.dataset import SubTrialStatus, reference_file_name
from gripkit.dataset.labels import TargetSettings, sub_trial_targets_mm
from gripkit.dataset.rigcheck import mm_per_count
from gripkit.errors import DataError
from gripkit.train.pack_reader import (
    MAX_FRAMES,
    PACK_FORMAT,
    PackFile,
    check_images,
    pack_image_loader,
    pack_reference_loader,
)

ImageLoader = Callable[[], list[tuple[np.ndarray, ...]]]
ReferenceLoader = Callable[[], tuple[np.ndarray, ...]]
MAX_OPENING_MM = 300.0
MAX_SPEED_MM_S = 1000.0
"""Beyond these a recorded value is a damaged file, not a gripper (a 2F-140 opens 140 mm at ≤ 250 mm/s)."""


@dataclass(frozen=True)
class Source:
    """One dataset (folder or pack): where it is and the rig it was recorded on."""

    path: Path
    agents: int
    sensor_serials: tuple[str, ...]
    simulated: bool

    @property
    def label(self) -> str:
        return str(self.path)


@dataclass(frozen=True)
class SubTrialData:
    """The training view of one complete sub-trial; arrays are (frames, agents)."""

    source: Source
    trial: str
    material: str
    sub_trial: int
    opening_mm: np.ndarray
    velocity_mm_s: np.ndarray
    target_mm: np.ndarray
    load_images: ImageLoader
    load_references: ReferenceLoader | None = None
    """Each agent's no-contact reference of the trial (None: the trial has none)."""

    @property
    def trial_key(self) -> str:
        """Unique across sources: the split is made on these, never on frames."""
        return f"{self.source.label}::{self.trial}"

    @property
    def frames(self) -> int:
        return int(self.target_mm.shape[0])


def open_sources(
    paths: Sequence[Path], targets: TargetSettings | None = None
) -> tuple[list[Source], list[SubTrialData]]:
    """Every complete sub-trial of the given datasets, its targets by `targets` (default: the default rule);
    refuses datasets whose rigs disagree on the agents."""
    targets = targets or TargetSettings()
    if not paths:
        raise DataError("no dataset given: name one or more dataset folders or .h5 packs")
    sources: list[Source] = []
    subs: list[SubTrialData] = []
    seen: set[Path] = set()
    for path in paths:
        path = Path(path)
        if path.resolve() in seen:
            raise DataError(f"{path}: named twice (its frames would count double)")
        seen.add(path.resolve())
        if path.is_dir():
            source, items = _read_folder(path, targets)
        elif path.is_file() and path.suffix in (".h5", ".hdf5"):
            source, items = _read_pack(path, targets)
        elif not path.exists():
            raise DataError(f"{path}: no such dataset folder or pack")
        else:
            raise DataError(f"{path}: not a dataset folder or an .h5 pack")
        if not items:
            raise DataError(f"{path}: no complete sub-trial to train on (only interrupted data, or none)")
        for item in items:
            _check_values(item)
        if sources:
            _check_same_rig(sources[0], source)
        sources.append(source)
        subs.extend(items)
    return sources, subs


def _check_values(sub: SubTrialData) -> None:
    """Refuse values no gripper records, naming the frame: they would only show up later as a NaN loss."""
    checks = (
        ("opening", sub.opening_mm, MAX_OPENING_MM, "mm"),
        ("target", sub.target_mm, MAX_OPENING_MM, "mm"),
        ("velocity", sub.velocity_mm_s, MAX_SPEED_MM_S, "mm/s"),
    )
    for what, values, limit, unit in checks:
        bad = ~np.isfinite(values) | (np.abs(values) > limit)
        if what != "velocity":
            bad |= values < 0
        if bad.any():
            frame, agent = (int(i) for i in np.argwhere(bad)[0])
            raise DataError(
                f"{sub.source.path}: {sub.trial} sub-trial {sub.sub_trial} frame {frame}: agent {agent + 1}'s "
                f"{what} is {values[frame, agent]:.6g} {unit} (a damaged recording?)"
            )


def _check_same_rig(first: Source, other: Source) -> None:
    if first.agents != other.agents:
        raise DataError(
            f"{other.path} was recorded with {other.agents} agent(s), {first.path} with {first.agents}: "
            "train on datasets of one rig"
        )
    if first.sensor_serials != other.sensor_serials:
        mine = ", ".join(f"agent {i} = {s}" for i, s in enumerate(first.sensor_serials, 1))
        theirs = ", ".join(f"agent {i} = {s}" for i, s in enumerate(other.sensor_serials, 1))
        raise DataError(
            f"{other.path} has sensors {theirs} but {first.path} has {mine}: the agent order and sensors must "
            "agree (sensors differ, and training fixes which one is agent 1)"
        )


def _rig_source(path: Path, meta: dict[str, Any], agents: int) -> Source:
    rig = meta.get("rig") if isinstance(meta.get("rig"), dict) else {}
    listed = rig.get("agents") if isinstance(rig.get("agents"), list) else []
    serials = []
    for entry in listed[:agents]:
        sensor = entry.get("sensor") if isinstance(entry, dict) else None
        serial = sensor.get("serial") if isinstance(sensor, dict) else None
        serials.append(str(serial) if serial else "")  # "": not recorded (an imported dataset)
    return Source(path, agents, tuple(serials), bool(rig.get("simulated")))


def _read_folder(path: Path, settings: TargetSettings) -> tuple[Source, list[SubTrialData]]:
    from gripkit.dataset import open_dataset

    dataset = open_dataset(path)
    agents = int(dataset.agents)
    source = _rig_source(path, dataset.meta, agents)
    items: list[SubTrialData] = []
    for trial in dataset.kept_trials():
        references = _folder_references(trial, agents)
        for sub in trial.sub_trials():
            targets = sub.targets_for(settings)
            if sub.status != SubTrialStatus.COMPLETE or targets is None or not sub.frames:
                continue
            frames = sub.frames
            commanded = np.array([r.commanded_opening_mm for r in frames], dtype=np.float64)
            times = np.array([r.sensor_timestamps_s for r in frames], dtype=np.float64)
            items.append(
                SubTrialData(
                    source=source,
                    trial=trial.name,
                    material=trial.material,
                    sub_trial=sub.index,
                    opening_mm=np.array([r.measured_opening_mm for r in frames], dtype=np.float64),
                    velocity_mm_s=command_velocity_mm_s(commanded, times),
                    target_mm=np.asarray(targets, dtype=np.float64).reshape(len(frames), agents),
                    load_images=_folder_loader(sub, [r.index for r in frames]),
                    load_references=references,
                )
            )
    return source, items


def _folder_references(trial: Any, agents: int) -> ReferenceLoader | None:
    """The trial's no-contact references, if trial.json lists one for every agent."""
    listed = trial.meta.get("reference_images")
    names = set(listed) if isinstance(listed, list) and all(isinstance(n, str) for n in listed) else set()
    if not all(reference_file_name(a) in names for a in range(1, agents + 1)):
        return None
    return lambda: tuple(trial.load_reference(a) for a in range(1, agents + 1))


def _folder_loader(sub: Any, indices: list[int]) -> ImageLoader:
    def load() -> list[tuple[np.ndarray, ...]]:
        return [tuple(sub.load_images(i)) for i in indices]

    return load


def _read_pack(path: Path, settings: TargetSettings) -> tuple[Source, list[SubTrialData]]:
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise DataError(f"{path}: not a readable HDF5 pack ({exc})") from None
    with h5:
        pack = PackFile(h5, path)
        if h5.attrs.get("format") != PACK_FORMAT:
            raise DataError(f"{path}: not a gripkit pack (format {h5.attrs.get('format')!r})")
        meta = pack.json_attr(h5, "dataset_json", "/")
        if not isinstance(meta, dict):
            raise pack.fail("/", "attribute 'dataset_json' is not a JSON object")
        agents = pack.attr(h5, "agents", (int,), "/")
        if agents not in (1, 2):
            raise pack.fail("/", f"attribute 'agents' is {agents}, not 1 or 2")
        source = _rig_source(path, meta, agents)
        counts = mm_per_count(meta.get("rig"), agents) if meta.get("source") is None else (None,) * agents
        items = list(_pack_sub_trials(pack, source, settings, counts))
    return source, items


def _pack_sub_trials(
    pack: PackFile, source: Source, settings: TargetSettings, rig_counts: tuple[float | None, ...]
) -> Iterator[SubTrialData]:
    path, agents = pack.path, source.agents
    trials = pack.group(pack.h5, "trials", "")
    for trial_name in trials:
        where = f"trials/{trial_name}"
        trial = pack.group(trials, trial_name, "trials")
        material = pack.attr(trial, "material", (str,), where)
        has_references = all(f"reference_{a}" in trial for a in range(1, agents + 1))
        if has_references:
            for a in range(1, agents + 1):
                pack.dataset(trial, f"reference_{a}", where, kind="u", shape=(None, None, 3))
        references = pack_reference_loader(path, where, agents) if has_references else None
        for key in trial:
            if not key.startswith("sub_"):
                continue
            at = f"{where}/{key}"
            sub = pack.group(trial, key, where)
            if pack.attr(sub, "status", (str,), at) != SubTrialStatus.COMPLETE:
                continue
            if "target_mm" not in sub:
                raise DataError(f"{path}: {at} has no target_mm (a pack of an older gripkit): pack the dataset again")
            index = pack.attr(sub, "index", (int,), at)
            active = pack.attr(sub, "active_agent", (int,), at)
            if not 1 <= active <= agents:
                raise pack.fail(at, f"attribute 'active_agent' is {active}, not an agent of {agents}")
            first = pack.dataset(sub, "commanded_opening_mm", at, kind="fiu", shape=(None, agents))
            frames = int(first.shape[0])
            if not 0 < frames <= MAX_FRAMES:
                raise pack.fail(at, f"{frames} frames (at most {MAX_FRAMES} in a sub-trial)")
            shape = (frames, agents)
            commanded = pack.array(sub, "commanded_opening_mm", at, kind="fiu", shape=shape).astype(np.float64)
            times = pack.array(sub, "sensor_timestamps_s", at, kind="fiu", shape=shape).astype(np.float64)
            openings = pack.array(sub, "measured_opening_mm", at, kind="fiu", shape=shape).astype(np.float64)
            pack.dataset(sub, "target_mm", at, kind="fiu", shape=shape)
            label = float(pack.array(sub, "labels_mm", at, kind="fiu", shape=(agents,))[active - 1])
            counts = rig_counts
            if "mm_per_count" in sub:  # a version-3 pack: each gripper's own count
                own = pack.array(sub, "mm_per_count", at, kind="fiu", shape=(agents,))
                counts = tuple(None if not np.isfinite(c) else float(c) for c in own)
            targets = sub_trial_targets_mm(material, True, openings, label if np.isfinite(label) else None,
                                           settings=settings, mm_per_count=counts)
            if targets is None:
                continue
            check_images(pack, sub, at, frames, agents)
            yield SubTrialData(
                source=source,
                trial=str(trial_name),
                material=material,
                sub_trial=index,
                opening_mm=openings,
                velocity_mm_s=command_velocity_mm_s(commanded, times),
                target_mm=np.asarray(targets, dtype=np.float64).reshape(frames, agents),
                load_images=pack_image_loader(path, at, agents),
                load_references=references,
            )
