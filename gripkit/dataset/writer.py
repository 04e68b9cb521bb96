"""The dataset folder's only writer. `DatasetWriter.create` starts a dataset, `.resume` continues one recorded
with the same protocol and rig (finalising a killed run's leftovers first); both hold the dataset's lock until
`close`, which a `with` block calls. Trials are numbered across the dataset and written one at a time.

Order of writes: a trial's folder is staged with its trial.json and renamed into place; its sub-trials are
written (`trial_writer`); trial.json is rewritten when it ends, and dataset.json's index last.
"""

from __future__ import annotations

import atexit
import logging
import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from gripkit.clock import Clock, RealClock
from gripkit.closing import ClosedOnExit
from gripkit.console import note
from gripkit.dataset.folders import trial_numbers_on_disk
from gripkit.dataset.fsio import io_error, write_json_atomic
from gripkit.dataset.lock import DatasetLock
from gripkit.dataset.names import DATASET_FILE, LOCK_FILE, TRIAL_FILE, VERSION, TrialStatus, partial_trial_folder_name
from gripkit.dataset.protocol import Protocol
from gripkit.dataset.reader import read_dataset_meta
from gripkit.dataset.records import IndexEntry, Timestamp, TrialRecord, new_dataset_json, utc_now, with_index_entry
from gripkit.dataset.recovery import finalise_leftovers
from gripkit.dataset.rigcheck import check_rig, rig_difference
from gripkit.dataset.trial_writer import TrialWriter
from gripkit.errors import DataError, UsageError
from gripkit.files.atomic import fsync_folder, temporary_path

log = logging.getLogger(__name__)


class DatasetWriter(ClosedOnExit):
    """The dataset folder's only writer: trials are numbered across the dataset and finished in order.

    Until `close` (or the end of its `with` block, or of the process) it holds the dataset's lock; `close`
    also stops a trial left unfinished, writing the pairs its sub-trial had queued, so `--resume` can finalise
    it. A writer never closed is closed when the process exits (an unhandled exception keeps its pairs too).
    """

    def __init__(self, root: Path, meta: dict[str, Any], protocol: Protocol, clock: Clock, lock: DatasetLock) -> None:
        self.root = root
        self.meta = meta
        self.protocol = protocol
        self.clock = clock
        self._lock = lock
        self._next_number = 1 + max(trial_numbers_on_disk(root), default=0)
        self._last_complete_first_agent: int | None = None
        self._judgeable: tuple[TrialRecord, int | None] | None = None
        """The trial finished last, with the first agent the alternation had before it: the one the operator may
        still discard or annotate (`judge_trial`)."""
        self._open_trial: TrialWriter | None = None
        self._frame_shape: tuple[int, ...] | None = None
        atexit.register(self.close)

    @classmethod
    def create(
        cls, root: Path, *, rig: dict[str, Any], protocol: Protocol, clock: Clock | None = None
    ) -> DatasetWriter:
        """Start a new dataset in `root` (created if missing); refuses a folder that already holds files."""
        root = Path(root)
        check_destination(root, resume=False, protocol=protocol)
        return cls._start(root, rig, protocol, clock, resuming=False)

    @classmethod
    def _start(
        cls, root: Path, rig: dict[str, Any], protocol: Protocol, clock: Clock | None, *, resuming: bool
    ) -> DatasetWriter:
        check_rig(rig)
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise io_error(root, exc) from None
        lock = DatasetLock(root)
        try:
            left = creation_leftovers(root)
            if resuming or left:
                held = ", ".join([LOCK_FILE, *left])
                note(log, "%s: holds only what a collection killed while creating it left (%s): %s", root, held,
                     "nothing to resume, starting the dataset fresh" if resuming else "starting the dataset fresh")
            meta = new_dataset_json(rig, protocol, utc_now())
            write_json_atomic(root / DATASET_FILE, meta)
        except BaseException:
            lock.release()
            raise
        return cls(root, meta, protocol, clock or RealClock(), lock)

    @classmethod
    def resume(
        cls, root: Path, *, rig: dict[str, Any], protocol: Protocol, clock: Clock | None = None
    ) -> DatasetWriter:
        """Continue a dataset recorded with the same protocol and rig, finalising a killed run's leftovers."""
        root = Path(root)
        meta = check_destination(root, resume=True, protocol=protocol)
        if meta is None:  # a folder a collection was killed in while creating it: nothing recorded yet
            return cls._start(root, rig, protocol, clock, resuming=True)
        check_rig(rig)
        difference = rig_difference(meta.get("rig"), rig)
        if difference:
            raise DataError(f"{root}: rig differs from the dataset's: {difference}")
        writer = cls(root, meta, protocol, clock or RealClock(), DatasetLock(root))
        try:
            writer._finalise_leftovers()
        except BaseException:
            writer.close()
            raise
        return writer

    def close(self) -> None:
        """Stop writing and give back the dataset's lock (idempotent; never raises). An unfinished trial stays
        "in_progress" with its sub-trial in flight kept as `.sub_k.partial/`: `--resume` finalises both."""
        if self._open_trial is not None:
            self._open_trial.close()
            self._open_trial = None
        self._lock.release()
        atexit.unregister(self.close)

    @property
    def closed(self) -> bool:
        return not self._lock.held

    def check_open(self) -> None:
        if self.closed:
            raise DataError(f"{self.root}: the dataset writer is closed")

    @property
    def next_trial_number(self) -> int:
        """The number `begin_trial` gives the next trial (numbering spans the whole dataset)."""
        return self._next_number

    @property
    def next_first_active_agent(self) -> int:
        """The first active agent the next trial must have: swapped from the last complete trial's."""
        return self.protocol.next_first_active_agent(self._last_complete_first_agent)

    def begin_trial(
        self,
        *,
        material: str,
        sim_object: str | None,
        seed: int,
        nominal_initial_width_mm: float,
        nominal_slip_opening_mm: float,
        initial_width_mm: float,
        slip_opening_mm: float,
        first_active_agent: int,
    ) -> TrialWriter:
        """Create the next trial's folder and its trial.json ("in_progress")."""
        self.check_open()
        if self._open_trial is not None:
            raise DataError(f"{self._open_trial.path}: trial still open; finish it first")
        widths = {
            "nominal_initial_width_mm": nominal_initial_width_mm,
            "nominal_slip_opening_mm": nominal_slip_opening_mm,
            "initial_width_mm": initial_width_mm,
            "slip_opening_mm": slip_opening_mm,
        }
        for key, value in widths.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise DataError(f"{self.root}: {key} must be a finite number, got {value!r}")
        if first_active_agent not in (1, 2):
            raise DataError(f"{self.root}: first_active_agent must be 1 or 2, got {first_active_agent!r}")
        number = self._next_number
        record = TrialRecord.begin(
            number,
            material=str(material),
            sim_object=sim_object,
            seed=int(seed),
            **{key: float(value) for key, value in widths.items()},
            first_active_agent=first_active_agent,
            started=Timestamp.now(self.clock),
        )
        staging = self.root / partial_trial_folder_name(number)
        try:
            staging.mkdir()
        except OSError as exc:
            raise io_error(staging, exc) from None
        write_json_atomic(staging / TRIAL_FILE, record.to_json())
        try:
            os.rename(staging, self.root / record.name)
            fsync_folder(self.root)
        except OSError as exc:
            raise io_error(self.root / record.name, exc) from None
        self._next_number = number + 1
        self._open_trial = TrialWriter(self, record)
        return self._open_trial

    def check_frame_shape(self, shape: tuple[int, ...], what: str) -> None:
        """All images of a dataset have one size: the first one written in this run sets it."""
        if self._frame_shape is None:
            self._frame_shape = tuple(shape)
        elif tuple(shape) != self._frame_shape:
            raise DataError(f"{what} is {shape}, the other images of this run are {self._frame_shape}")

    def judge_trial(self, name: str, *, discarded: bool, note: str | None = None) -> TrialRecord:
        """The operator's word on the complete trial just finished: kept, or marked discarded (it stays on disk,
        with its note, and the next trial's first active agent is the one this trial had); the note is one line.
        Rewrites trial.json, then the index, atomically."""
        self.check_open()
        judgeable = self._judgeable
        if judgeable is None or judgeable[0].name != name or judgeable[0].status != TrialStatus.COMPLETE:
            raise DataError(f"{self.root / name}: only the complete trial just finished can be kept or discarded")
        record, before = self._judgeable
        note = None if note is None else (" ".join(str(note).split()) or None)
        judged = replace(record, status=TrialStatus.DISCARDED if discarded else record.status, note=note)
        write_json_atomic(self.root / record.name / TRIAL_FILE, judged.to_json())
        if discarded:
            self._last_complete_first_agent = before
        self.meta["trials"] = with_index_entry(self.meta["trials"], IndexEntry.of(judged))
        write_json_atomic(self.root / DATASET_FILE, self.meta)
        self._judgeable = None
        return judged

    def _trial_finished(self, trial: TrialWriter) -> None:
        self._open_trial = None
        self._judgeable = (trial.record, self._last_complete_first_agent)
        if trial.record.status == TrialStatus.COMPLETE:
            self._last_complete_first_agent = trial.record.first_active_agent
        self.meta["trials"] = with_index_entry(self.meta["trials"], IndexEntry.of(trial.record))
        write_json_atomic(self.root / DATASET_FILE, self.meta)

    def _finalise_leftovers(self) -> None:
        """Turn what a killed run left behind into interrupted data, then bring the index up to date."""
        self.meta["trials"], self._last_complete_first_agent = finalise_leftovers(self.root, self.meta["trials"])
        write_json_atomic(self.root / DATASET_FILE, self.meta)


_CREATION_TMP = temporary_path(Path(DATASET_FILE)).name
"""What `write_atomic` leaves of dataset.json when the run creating the dataset is killed mid-write."""


def creation_leftovers(root: Path) -> list[str]:
    """The leftovers of a killed creation in `root` other than the lock: the half-written dataset.json."""
    return [_CREATION_TMP] if (root / _CREATION_TMP).exists() else []


def _only_creation_leftovers(root: Path) -> bool:
    """`root` holds nothing but the lock and a half-written dataset.json (or nothing at all)."""
    return all(p.name in (LOCK_FILE, _CREATION_TMP) for p in root.iterdir())


def check_destination(root: Path, *, resume: bool, protocol: Protocol) -> dict[str, Any] | None:
    """Refuse, without writing anything, a folder that `DatasetWriter.create` (resume False) or `.resume` would
    refuse for this protocol, so a command can say so before it opens devices or asks for measurements.

    Returns the dataset.json of a dataset to resume (None for a new one). An --out that is taken, or a resume of
    nothing, is bad input (exit 2, as for every command's existing output); a dataset that differs is data.
    """
    root = Path(root)
    if not resume:
        if root.exists() and not root.is_dir():
            raise UsageError(f"{root}: exists and is not a folder")
        if root.is_dir() and not _only_creation_leftovers(root):
            if (root / DATASET_FILE).exists():
                raise UsageError(f"{root}: already a dataset; continue it by resuming or choose another output folder",
                                 settings=("resuming", "another output folder"))
            raise UsageError(f"{root}: exists and is not empty; choose another output folder",
                             settings=("another output folder",))
        return None
    if not root.is_dir():
        raise UsageError(f"{root}: no dataset to resume (folder missing); start one without resuming",
                         settings=("without resuming",))
    if _only_creation_leftovers(root) and not (root / DATASET_FILE).exists():
        return None  # killed while it was created: `DatasetWriter.resume` starts it fresh, and says so
    meta = read_dataset_meta(root)
    if meta.get("source") is not None:
        raise DataError(f"{root}: an imported dataset ({meta['source']}) cannot be continued by a collection")
    if meta.get("version") != VERSION:
        raise DataError(
            f"{root}: the dataset is format {meta.get('version')} (the old labels) and this gripkit writes format "
            f"{VERSION}: start a new dataset in another output folder (versions are not mixed in one folder)",
            settings=("another output folder",),
        )
    if meta.get("protocol_sha256") != protocol.sha256:
        recorded = meta.get("protocol") or {}
        raise DataError(
            f"{root}: protocol differs: the dataset was recorded with {recorded.get('name')!r} "
            f"v{recorded.get('version')} (sha256 {str(meta.get('protocol_sha256'))[:12]}), this run uses "
            f"{protocol.name!r} v{protocol.version} (sha256 {protocol.sha256[:12]})"
        )
    return meta
