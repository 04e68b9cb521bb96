"""Packs a validated dataset folder into one HDF5 file that a training script reads without the folders.

Layout of the file::

    /                        attrs: format "gripkit-slippage-h5", version 3, agents (A: 2, or 1 for a
                             one-sensor import), dataset_version (the folder's format), dataset_json
    /trials/trial_012        attrs: trial_json, name, material, status, first_active_agent
        reference_1, reference_2           (H, W, 3) uint8, the no-contact reference frames (none if imported)
        sub_2/               attrs: frames_json, folder, status, index, active_agent
            images_1 .. images_A           (F, H, W, 3) uint8, one frame per chunk, gzip (lossless)
            measured_opening_mm, commanded_opening_mm, velocity_mm_s, sensor_timestamps_s, current_ma  (F, A) f8
            sensor_counters, fault         (F, A) int64 (-1 where not recorded)
            object                         (F, A) strings (gOBJ; "" where not recorded)
            slip                           (F, A) bool
            phase                          (F,) strings: what the routine did (grasp, open, past_slip, close)
            target_mm                      (F, A) f8: each frame's terminal target per agent, by the rule of
                                           `gripkit.dataset.labels` (NaN in an interrupted sub-trial)
            labels_mm                      (A,) f8: the sub-trial's label, S for every agent (NaN where there is
                                           none: interrupted, or `empty`, whose targets are displacements)
            mm_per_count                   (A,) f8: each gripper's position count (NaN: unknown, an import),
                                           so that a reader can compute the targets by another rule
    /index/                  one row per frame, for training:
        trial, sub_trial, frame, active_agent (N,) int32; target_mm (N, A) f8; labels_mm (N, A) f8; material,
        group (N,) strings (group = "trials/trial_012/sub_2", images at group/images_k[frame]); interrupted (N,)
        bool

Targets and labels are the reader's: a format-1 folder is packed relabelled. Only complete sub-trials are packed
unless `include_interrupted` (then /index/interrupted marks their rows).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset import SubTrial, SubTrialStatus, Trial, open_dataset
from gripkit.dataset.lock import OutputLock, refuse_while_written
from gripkit.dataset.validate import check_dataset
from gripkit.errors import DataError
from gripkit.files.atomic import atomic_path
from gripkit.interrupts import check_stop, deferred_stop

PACK_FORMAT = "gripkit-slippage-h5"
PACK_VERSION = 3
"""2: no phase and mm_per_count per sub-trial."""
_ARRAYS = (
    ("measured_opening_mm", np.float64),
    ("commanded_opening_mm", np.float64),
    ("velocity_mm_s", np.float64),
    ("sensor_timestamps_s", np.float64),
    ("current_ma", np.float64),
    ("slip", np.bool_),
)
_CODES = ("sensor_counters", "fault")
"""Integer signals; -1 where the source did not record them."""


def pack_dataset(
    root: Path, out: Path, *, include_interrupted: bool = False, progress: Callable[[int, int], None] | None = None,
    force: bool = False,
) -> Path:
    """Write the dataset at `root` into the HDF5 file `out` (via a temporary file and a rename, replacing a file
    there only with `force`); return `out`. `progress(done, total)` follows the trials as they are packed.

    Refuses a dataset with validation problems: a training set must not inherit a broken label. `out` is claimed
    from the start (`OutputLock`): a second pack to it is refused, and neither removes the other's file in flight.
    """
    root, out = Path(root), Path(out)
    if out.resolve().is_relative_to(root.resolve()):
        raise DataError(f"{out}: write the pack outside the dataset folder {root}")
    if not out.parent.is_dir():
        raise DataError(f"{out}: folder {out.parent} does not exist")
    with OutputLock(out):
        return _pack(root, out, include_interrupted, progress, force)


def _pack(
    root: Path, out: Path, include_interrupted: bool, progress: Callable[[int, int], None] | None, force: bool
) -> Path:
    import h5py

    refuse_while_written(root, "pack")
    report = check_dataset(root)
    if report.problems:
        raise DataError(
            f"{root}: {len(report.problems)} validation problem(s), first: {report.problems[0]}; "
            "run the dataset's validation and fix them before packing", settings=("the dataset's validation",)
        )
    dataset = open_dataset(root)
    index = _Index(dataset.agents)
    # A stop signal is only recorded while h5py works (raised there, it can be swallowed by a weakref
    # callback and the pack would finish); each frame checks it, and the temporary file always goes.
    with deferred_stop():
        check_stop()
        with atomic_path(out, overwrite=force) as tmp:
            with h5py.File(tmp, "w") as h5, ThreadPoolExecutor(max_workers=2) as pool:
                h5.attrs["format"] = PACK_FORMAT
                h5.attrs["version"] = PACK_VERSION
                h5.attrs["agents"] = dataset.agents
                h5.attrs["dataset_version"] = dataset.version
                h5.attrs["dataset_json"] = json.dumps(dataset.meta)
                trials = h5.create_group("trials")
                all_trials = dataset.kept_trials()
                for done, trial in enumerate(all_trials, start=1):
                    _pack_trial(trials, trial, pool, index, include_interrupted)
                    if progress is not None:
                        progress(done, len(all_trials))
                index.write(h5.create_group("index"))
            check_stop()
    return out


class _Index:
    """The flat per-pair index, gathered while packing."""

    def __init__(self, agents: int) -> None:
        self.agents = agents
        self.rows: dict[str, list[Any]] = {
            k: [] for k in ("trial", "sub_trial", "frame", "active_agent", "target_mm", "labels_mm", "material",
                            "group", "interrupted")
        }

    def add(self, trial: Trial, sub: SubTrial, group: str, labels: np.ndarray, targets: np.ndarray) -> None:
        for record, target in zip(sub.frames, targets, strict=True):
            self.rows["trial"].append(trial.number)
            self.rows["sub_trial"].append(sub.index)
            self.rows["frame"].append(record.index)
            self.rows["active_agent"].append(sub.active_agent)
            self.rows["target_mm"].append(target)
            self.rows["labels_mm"].append(labels)
            self.rows["material"].append(trial.material)
            self.rows["group"].append(group)
            self.rows["interrupted"].append(sub.status != SubTrialStatus.COMPLETE)

    def write(self, group: Any) -> None:
        import h5py

        strings = h5py.string_dtype()
        for key in ("trial", "sub_trial", "frame", "active_agent"):
            group.create_dataset(key, data=np.asarray(self.rows[key], dtype=np.int32))
        for key in ("target_mm", "labels_mm"):
            rows = np.asarray(self.rows[key], dtype=np.float64).reshape(-1, self.agents)
            group.create_dataset(key, data=rows)
        group.create_dataset("material", data=np.asarray(self.rows["material"], dtype=object), dtype=strings)
        group.create_dataset("group", data=np.asarray(self.rows["group"], dtype=object), dtype=strings)
        group.create_dataset("interrupted", data=np.asarray(self.rows["interrupted"], dtype=np.bool_))


def _image_dataset(group: Any, name: str, shape: tuple[int, ...]) -> Any:
    return group.create_dataset(
        name, shape=shape, dtype=np.uint8, chunks=(1, *shape[1:]), compression="gzip", compression_opts=1
    )


def _pack_trial(parent: Any, trial: Trial, pool: ThreadPoolExecutor, index: _Index, include_interrupted: bool) -> None:
    group = parent.create_group(trial.name)
    group.attrs["trial_json"] = json.dumps(trial.meta)
    group.attrs["name"] = trial.name
    group.attrs["material"] = trial.material
    group.attrs["status"] = trial.status
    group.attrs["first_active_agent"] = int(trial.meta.get("first_active_agent") or 0)
    for name in trial.meta.get("reference_images") or []:
        agent = int(Path(name).stem.rsplit("_", 1)[1])
        image = trial.load_reference(agent)
        group.create_dataset(f"reference_{agent}", data=image, compression="gzip", compression_opts=1)
    for sub in trial.sub_trials():
        if not sub.frames or (sub.status != SubTrialStatus.COMPLETE and not include_interrupted):
            continue
        _pack_sub_trial(group, trial, sub, pool, index)


def _pack_sub_trial(parent: Any, trial: Trial, sub: SubTrial, pool: ThreadPoolExecutor, index: _Index) -> None:
    import h5py

    name = f"sub_{sub.index}"
    group = parent.create_group(name)
    group.attrs["frames_json"] = json.dumps(sub.meta)
    group.attrs["folder"] = sub.folder
    group.attrs["status"] = sub.status
    group.attrs["index"] = sub.index
    group.attrs["active_agent"] = int(sub.active_agent)
    count, agents = len(sub.frames), index.agents
    images: list[Any] = []
    for position, shots in enumerate(pool.map(sub.load_images, [r.index for r in sub.frames])):
        check_stop()
        if not images:
            images = [_image_dataset(group, f"images_{k}", (count, *shots[0].shape)) for k in range(1, agents + 1)]
        for dataset, shot in zip(images, shots, strict=True):
            dataset[position] = shot
    for key, dtype in _ARRAYS:
        group.create_dataset(key, data=np.asarray([getattr(r, key) for r in sub.frames], dtype=dtype))
    for key in _CODES:
        codes = [[-1 if v is None else v for v in getattr(r, key)] for r in sub.frames]
        group.create_dataset(key, data=np.asarray(codes, dtype=np.int64))
    objects = [["" if o is None else o for o in r.object] for r in sub.frames]
    group.create_dataset("object", data=np.asarray(objects, dtype=object), dtype=h5py.string_dtype())
    labels = np.asarray(sub.labels_mm if sub.labels_mm is not None else (np.nan,) * agents, dtype=np.float64)
    targets = sub.targets_mm
    targets = np.full((count, agents), np.nan) if targets is None else targets
    group.create_dataset("labels_mm", data=labels)
    group.create_dataset("target_mm", data=targets)
    group.create_dataset("phase", data=np.asarray([p.value for p in sub.phases], dtype=object),
                         dtype=h5py.string_dtype())
    counts = [np.nan if c is None else c for c in sub.mm_per_count]
    group.create_dataset("mm_per_count", data=np.asarray(counts, dtype=np.float64))
    index.add(trial, sub, f"trials/{trial.name}/{name}", labels, targets)


def read_packed(path: Path) -> dict[str, Any]:
    """Read a whole pack back into memory (for tests and small checks): metadata, arrays and the index."""
    import h5py

    def decode(value: Any) -> Any:
        return value.decode() if isinstance(value, bytes) else value

    def read_group(group: Any) -> dict[str, Any]:
        data: dict[str, Any] = {"attrs": {k: decode(v) for k, v in group.attrs.items()}}
        for key, item in group.items():
            if isinstance(item, h5py.Group):
                data[key] = read_group(item)
            elif h5py.check_string_dtype(item.dtype) is not None:
                data[key] = item.asstr()[()]
            else:
                data[key] = item[()]
        return data

    path = Path(path)
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("format") != PACK_FORMAT:
                raise DataError(f"{path}: not a gripkit pack (format {h5.attrs.get('format')!r})")
            return read_group(h5)
    except OSError as exc:
        raise DataError(f"{path}: cannot read as HDF5 ({exc})") from None
