"""`gripkit dataset import-letac`: the LeTac-MPC dataset's real frames as a one-sensor gripkit dataset.

What it becomes (dataset format 2 with one agent, dataset.json "source": "letac-mpc import"):
- each (material, tr_<t>) → a trial, numbered 1, 2, ... over materials in name order then t; trial.json keeps
  the source folder names, x/y offsets and the exact source label; each dp_<k> folder → sub-trial k (in dp order);
- each JPEG → a lossless PNG with the same pixels (decoded to RGB, never resampled); its opening comes from its
  file name, the commanded opening is the same, the velocity 0 (frames of a folder are taken at rest);
- the label S (the trial's target opening, to 0.01 mm) is every frame's target, and slip = opening >= S - 0.05;
  `empty` trials have no label: each frame's target is its opening - 1.5 mm (`gripkit.dataset.labels`);
- what LeTac-MPC never recorded stays unknown (null): capture timestamps, counters, gOBJ, faults, currents,
  the protocol. Nothing is invented.
- it recorded no no-contact reference per trial either, but its `empty` trials are the same sensor with
  nothing held: each trial's `reference_1.png` is the per-pixel median of the empty trials' frames (for an
  empty trial, of the other empty trials' frames, so that its reference is not its own frames), and
  dataset.json says so. A source without empty trials gets no references.
- every JPEG's header is checked before it is decoded (`jpeg_check`): a declared size no tactile frame has
  is refused without allocating it.
- A trial without a label (not `empty`) has no target to train toward: it is skipped and counted, and
  dataset.json lists it.

The dataset is written into a hidden folder beside --out and renamed into place at the end, so a failure
(a bad JPEG, a full disk, Ctrl-C) leaves nothing at --out; an existing --out is replaced only with `force`,
only if it is a gripkit dataset or empty, and only once the new one is complete.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.collect.letac.jpeg_check import jpeg_problem
from gripkit.collect.letac.reader import SourceFolder, SourceFrame, SourceTrial, scan_letac
from gripkit.dataset import (
    DATASET_FILE,
    FORMAT,
    FRAMES_FILE,
    TRIAL_FILE,
    VERSION,
    IndexEntry,
    SubTrialEntry,
    SubTrialStatus,
    TrialRecord,
    TrialStatus,
    complete_folder_name,
    encode_png,
    reference_file_name,
    trial_folder_name,
)
from gripkit.dataset import labels as rule
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import write_fsynced
from gripkit.dataset.lock import OutputLock
from gripkit.dataset.protocol import EMPTY_MATERIAL
from gripkit.errors import DataError
from gripkit.files.atomic import fsync_folder
from gripkit.files.swap import occupied, restore_replaced, swap_into_place
from gripkit.interrupts import check_stop, deferred_stop

SOURCE = "letac-mpc import"
NOT_RECORDED = (
    "LeTac-MPC recorded no capture timestamps, frame counters, gOBJ, faults, currents, velocities or no-contact "
    "reference frames: they are null here (velocities 0: each folder's frames are taken at rest; references "
    "derived from the empty trials, see reference_frames)"
)
REFERENCE_RULE = (
    "derived: the per-pixel median of the empty trials' frames (for an empty trial, of the other empty "
    "trials' frames where there are others), the same sensor with nothing held; LeTac-MPC recorded none per trial"
)
REFERENCE_FRAMES_MAX = 200
"""Empty frames the median is taken over (evenly spread): enough for the sensor's shading, bounded memory."""
Progress = Callable[[int, int], None]
"""Called with (frames written, frames to write)."""


@dataclass(frozen=True)
class ImportSummary:
    """What an import wrote."""

    out: Path
    trials: int
    sub_trials: int
    frames: int
    labelled_trials: int
    empty_trials: int
    skipped_unlabelled: tuple[str, ...]
    """Trials with no label in the source ("gel tr_5"), not imported."""
    frame_size: tuple[int, int]
    """(width, height) of every frame."""
    labels_from: str
    seconds: float

    def to_json(self) -> dict[str, Any]:
        return {**self.__dict__, "out": str(self.out), "skipped_unlabelled": list(self.skipped_unlabelled),
                "frame_size": list(self.frame_size)}


def import_letac(src: Path, out: Path, *, force: bool = False, progress: Progress | None = None) -> ImportSummary:
    """Convert the LeTac-MPC dataset at `src` into a gripkit dataset at `out`; see the module docstring."""
    started = time.perf_counter()
    src, out = Path(src), Path(out)
    check_import_destination(src, out, force=force)  # before the claim: a missing folder is named as such
    with OutputLock(out):  # a second import into the same --out is refused before it touches anything
        try:
            restored = restore_replaced(out)  # a forced import killed between its renames: the old dataset is back
        except OSError as exc:
            raise DataError(f"{out}: cannot put back the dataset a stopped import had moved aside "
                            f"({exc.strerror or exc})") from None
        if restored:
            check_import_destination(src, out, force=force)
        return _import_claimed(src, out, force, progress, started)


def _import_claimed(src: Path, out: Path, force: bool, progress: Progress | None, started: float) -> ImportSummary:
    source = scan_letac(src)
    kept = [t for t in source.trials if t.material == EMPTY_MATERIAL or t.label_mm is not None]
    skipped = tuple(f"{t.material} tr_{t.trial}" for t in source.trials if t not in kept)
    if not kept:
        raise DataError(f"{src}: no trial has a label (labels from {source.labels_from}); nothing to import")
    references = _references(kept)  # before the staging folder: a bad empty frame leaves nothing behind
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.importing-", dir=out.parent))
    except OSError as exc:
        raise DataError(f"cannot write {out}: {exc.strerror or exc} (creating a folder in {out.parent})") from None
    total = sum(len(f.frames) for t in kept for f in t.folders)
    # A stop signal is only recorded while the frames are written and checked after each one, so the
    # staging folder is always removed (see gripkit.interrupts).
    with deferred_stop():
        try:
            with ThreadPoolExecutor(max_workers=2, thread_name_prefix="gripkit-import") as pool:  # waits on failure
                writer = _Writer(tmp, total, pool, progress)
                entries = [writer.write_trial(number, trial, references.get(id(trial)))
                           for number, trial in enumerate(kept, start=1)]
                dataset = _dataset_json(source.root, source.labels_from, writer, entries, skipped, bool(references))
                writer.write_json(tmp / DATASET_FILE, dataset)
            fsync_folder(tmp)
            check_stop()
            _move_into_place(tmp, out, force)
        except _WriteFailed as exc:
            doing = exc.doing or f"writing {exc.path.relative_to(tmp)}"
            raise DataError(f"cannot write {out}: {exc.reason} ({doing}); nothing was left at {out}") from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # gone after the rename; a failed import leaves nothing
    width, height = writer.frame_size or (0, 0)
    return ImportSummary(
        out=out, trials=len(kept), sub_trials=sum(len(t.folders) for t in kept), frames=writer.written,
        labelled_trials=sum(1 for t in kept if t.material != EMPTY_MATERIAL),
        empty_trials=sum(1 for t in kept if t.material == EMPTY_MATERIAL), skipped_unlabelled=skipped,
        frame_size=(width, height), labels_from=source.labels_from, seconds=time.perf_counter() - started,
    )


def check_import_destination(src: Path, out: Path, *, force: bool) -> None:
    """Refuse, before reading any frame, an --out that exists (without `force`), is not ours to replace, or
    lies inside SRC (or holds it)."""
    if not src.is_dir():
        raise DataError(f"{src}: no such folder (expected the LeTac-MPC dataset folder)")
    source, target = src.resolve(), out.resolve()
    if target == source or source in target.parents or target in source.parents:
        raise DataError(f"{out}: the output folder must lie outside the source {src} (and not contain it)",
                        settings=("the output folder",))
    if not out.parent.is_dir():
        raise DataError(f"{out}: folder {out.parent} does not exist")
    if not (out.exists() or out.is_symlink()):
        return
    if not force:
        raise DataError(f"{out}: already exists; choose another output folder, or replace it",
                        settings=("another output folder", "replace it"))
    if out.is_symlink() or not out.is_dir():
        raise DataError(f"{out}: exists and is not a folder; not replaced, even when replacing",
                        settings=("when replacing",))
    if any(out.iterdir()) and not (out / DATASET_FILE).is_file():
        raise DataError(f"{out}: exists and is not a gripkit dataset; not replaced, even when replacing",
                        settings=("when replacing",))


class _WriteFailed(Exception):
    def __init__(self, path: Path, reason: str, doing: str = "") -> None:
        super().__init__(reason)
        self.path = path
        self.reason = reason
        self.doing = doing


class _Writer:
    """Writes trials into the staging folder: PNGs on two threads, JSON after them."""

    def __init__(self, root: Path, total: int, pool: ThreadPoolExecutor, progress: Progress | None) -> None:
        self.root = root
        self.total = total
        self.progress = progress
        self.written = 0
        self.frame_size: tuple[int, int] | None = None
        self._pool = pool

    def write_trial(self, number: int, trial: SourceTrial, reference: np.ndarray | None) -> dict[str, Any]:
        """Write one trial (with its derived reference, if any); return its entry of the dataset index."""
        name = trial_folder_name(number)
        path = self.root / name
        self._mkdir(path)
        if reference is not None:
            self._write(path / reference_file_name(1), encode_png(reference))
        slip = None if trial.material == EMPTY_MATERIAL else rule.slippage_opening_mm(trial.label_mm)  # type: ignore[arg-type]
        subs = [self._write_sub_trial(path, index, folder, trial.material, slip)
                for index, folder in enumerate(trial.folders, start=1)]
        record = TrialRecord(
            trial=number, name=name, material=trial.material, sim_object=None, seed=None,
            nominal_initial_width_mm=None, nominal_slip_opening_mm=None, initial_width_mm=None, slip_opening_mm=slip,
            first_active_agent=1, started=None, ended=None, status=TrialStatus.COMPLETE, interruption=None,
            sub_trials=tuple(subs), reference_images=() if reference is None else (reference_file_name(1),),
            source={"material_folder": trial.material, "trial": trial.trial, "label_mm": trial.label_mm,
                    "folders": [f.describe() for f in trial.folders]},
        )
        self.write_json(path / TRIAL_FILE, record.to_json())
        return IndexEntry.of(record).to_json()

    def _write_sub_trial(
        self, trial_path: Path, index: int, folder: SourceFolder, material: str, slip: float | None
    ) -> SubTrialEntry:
        records = [_record(k, frame, material, slip) for k, frame in enumerate(folder.frames)]
        last = records[-1].measured_opening_mm[0]
        path = trial_path / complete_folder_name(index, last if slip is None else slip)
        self._mkdir(path)
        jobs = [(path / r.files[0], f) for r, f in zip(records, folder.frames, strict=True)]
        for shape in self._pool.map(lambda job: self._convert(*job), jobs):
            check_stop()
            self._check_size(shape, folder)
            self.written += 1
            if self.progress is not None:
                self.progress(self.written, self.total)
        targets = rule.frame_targets_mm(material, [r.measured_opening_mm for r in records], slip)
        frames = []
        for record, frame, target in zip(records, folder.frames, targets, strict=True):
            source_file = frame.path.relative_to(folder.path.parent.parent).as_posix()
            frames.append({**record.to_json(), "target_mm": [float(t) for t in target], "source_file": source_file})
        self.write_json(path / FRAMES_FILE, {
            "sub_trial": index, "active_agent": 1, "stationary_agent": None, "slip_opening_mm": slip,
            "labels_mm": rule.sub_trial_labels_mm(material, slip, 1), **rule.rule_fields(material),
            "status": SubTrialStatus.COMPLETE.value, "interruption": None, "source": folder.describe(),
            "frames": frames,
        })
        return SubTrialEntry(index=index, folder=path.name, active_agent=1, status=SubTrialStatus.COMPLETE)

    def _convert(self, png: Path, frame: SourceFrame) -> tuple[int, ...]:
        """Decode one JPEG to RGB exactly as stored (no EXIF rotation, no resampling) and write it as PNG."""
        image = decode_jpeg(frame.path)
        self._write(png, encode_png(image))
        return tuple(image.shape)

    def _check_size(self, shape: tuple[int, ...], folder: SourceFolder) -> None:
        size = (shape[1], shape[0])
        if self.frame_size is None:
            self.frame_size = size
        elif size != self.frame_size:
            raise DataError(
                f"{folder.path}: a frame is {size[0]}x{size[1]}, the others {self.frame_size[0]}x"
                f"{self.frame_size[1]}: a dataset's images have one size, and nothing is resampled"
            )

    def write_json(self, path: Path, data: Any) -> None:
        self._write(path, (json.dumps(data, indent=1, allow_nan=False) + "\n").encode())

    def _mkdir(self, path: Path) -> None:
        try:
            path.mkdir()
        except OSError as exc:
            raise _WriteFailed(path, exc.strerror or str(exc)) from None

    def _write(self, path: Path, data: bytes) -> None:
        try:
            write_fsynced(path, data)  # a new file in the staging folder, which moves into place whole
        except OSError as exc:
            raise _WriteFailed(path, exc.strerror or str(exc)) from None


def decode_jpeg(path: Path) -> np.ndarray:
    """One source JPEG as RGB, exactly as stored; its header is checked before anything is decoded."""
    import cv2

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    problem = jpeg_problem(data)
    if problem is not None:
        raise DataError(f"{path}: {problem}")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None:
        raise DataError(f"{path}: not a decodable JPEG")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _references(trials: list[SourceTrial]) -> dict[int, np.ndarray]:
    """Each trial's derived no-contact reference (keyed by id of the trial), from the empty trials' frames."""
    empties = [t for t in trials if t.material == EMPTY_MATERIAL]
    if not empties:
        return {}

    def median(of: list[SourceTrial]) -> np.ndarray:
        frames = [f.path for t in of for folder in t.folders for f in folder.frames]
        step = max(1, len(frames) // REFERENCE_FRAMES_MAX)
        images = [decode_jpeg(p) for p in frames[::step][:REFERENCE_FRAMES_MAX]]
        shapes = {image.shape for image in images}
        if len(shapes) != 1:
            raise DataError(f"{of[0].folders[0].path}: the empty trials' frames differ in size ({sorted(shapes)})")
        return np.median(np.stack(images), axis=0).round().astype(np.uint8)

    everyone = median(empties)
    out = {id(t): everyone for t in trials if t.material != EMPTY_MATERIAL}
    for trial in empties:
        others = [t for t in empties if t is not trial]
        out[id(trial)] = median(others) if others else everyone
    return out


def _record(index: int, frame: SourceFrame, material: str, slip: float | None) -> FrameRecord:
    """What LeTac-MPC recorded of one frame: its opening. Everything else it did not record is unknown."""
    opening = frame.opening_mm
    slips = slip is not None and rule.expected_slip(material, 1, 1, opening, slip)
    return FrameRecord(
        index=index, sensor_timestamps_s=(math.nan,), sensor_counters=(None,), commanded_opening_mm=(opening,),
        measured_opening_mm=(opening,), velocity_mm_s=(0.0,), object=(None,), fault=(None,), current_ma=(math.nan,),
        slip=(slips,),
    )


def _dataset_json(
    src: Path, labels_from: str, writer: _Writer, trials: list[dict[str, Any]], skipped: tuple[str, ...],
    references: bool,
) -> dict[str, Any]:
    width, height = writer.frame_size or (0, 0)
    return {
        "format": FORMAT, "version": VERSION,
        "created": datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z"),
        "source": SOURCE,
        "import": {
            "from": str(src.resolve()), "labels_from": labels_from, "not_recorded": NOT_RECORDED,
            "reference_frames": REFERENCE_RULE if references else None, "skipped_unlabelled_trials": list(skipped),
            "target_rule": "the trial's label (to 0.01 mm) for every frame; empty: each frame's opening "
                           f"{rule.EMPTY_TARGET_DISPLACEMENT_MM:+g} mm",
        },
        "rig": {
            "simulated": False, "source": SOURCE, "safe_state": None,
            "agents": [{
                "agent": 1,
                "gripper": {"name": "gripper1", "model": "WSG-50", "serial": None, "limits": {}},
                "sensor": {"model": "GelSight (model not stated by the source)", "serial": None,
                           "frame_size": [width, height]},
            }],
        },
        "protocol": None, "protocol_sha256": None, "trials": trials,
    }


def _move_into_place(tmp: Path, out: Path, force: bool) -> None:
    """Rename the finished dataset to --out; a dataset it replaces (with `force`) is moved aside first and
    deleted only once the new one is in place (`files.swap`)."""
    if occupied(out) and not force:
        raise DataError(f"{out}: appeared during the import; choose another output folder",
                        settings=("another output folder",))
    try:
        swap_into_place(tmp, out)
    except OSError as exc:
        raise _WriteFailed(tmp, exc.strerror or str(exc), "moving the finished import into place") from None
