"""Writing one trial: its folder's trial.json and reference images (`TrialWriter`) and its sub-trials
(`SubTrialWriter`), in the protocol's order. A sub-trial is written into `.sub_k.partial/` through a
`PairSink` and renamed into place when it is committed (labelled by the rule) or aborted (interrupted)."""

from __future__ import annotations

import contextlib
import math
import os
import typing
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.clock import Clock
from gripkit.dataset import labels as _labels
from gripkit.dataset.folders import free_interrupted_name
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import io_error, write_atomic, write_json_atomic
from gripkit.dataset.journal import start_journal
from gripkit.dataset.names import (
    FRAMES_FILE,
    JOURNAL_FILE,
    MAX_PAIRS,
    MIN_OPENING_STEPS,
    RECORDED_AGENTS,
    TRIAL_FILE,
    SubTrialStatus,
    TrialStatus,
    complete_folder_name,
    partial_folder_name,
    reference_file_name,
)
from gripkit.dataset.png import check_image, encode_png
from gripkit.dataset.records import SubTrialEntry, SubTrialHeader, SubTrialRecord, Timestamp, TrialRecord
from gripkit.dataset.recovery import finalise_sub_trials
from gripkit.dataset.sink import PairSink
from gripkit.errors import DataError
from gripkit.files.atomic import fsync_folder


class TrialOwner(typing.Protocol):
    """What a trial needs of the dataset writer that opened it (`gripkit.dataset.writer.DatasetWriter`), declared
    here so the writer imports its trials and not the reverse."""

    root: Path
    clock: Clock

    def check_open(self) -> None: ...

    def check_frame_shape(self, shape: tuple[int, ...], what: str) -> None: ...

    def _trial_finished(self, trial: TrialWriter) -> None: ...


class SubTrialWriter:
    """One sub-trial in flight: pairs go to `.sub_k.partial/` until `commit` or `abort` names the folder."""

    def __init__(self, trial: TrialWriter, index: int, active_agent: int, slip_opening_mm: float) -> None:
        self.trial = trial
        self.index = index
        self.active_agent = active_agent
        self.slip_opening_mm = float(slip_opening_mm)
        self.path = trial.path / partial_folder_name(index)
        self.header = SubTrialHeader(sub_trial=index, active_agent=active_agent, slip_opening_mm=self.slip_opening_mm)
        self._count = 0
        self._done = False
        self._sink = PairSink(self.path, start_journal(self.path, self.header))

    def add_pair(self, images_rgb: tuple[np.ndarray, ...], record: FrameRecord) -> None:
        """Queue one pair (an image per sensor) for writing; raises `DataError` for a bad pair or an earlier
        write failure."""
        if self._done:
            raise DataError(f"{self.path}: sub-trial {self.index} is already closed")
        if self._sink.error is not None:
            raise self._sink.error
        if record.index != self._count:
            raise DataError(f"{self.path}: frame index {record.index} out of order, expected {self._count}")
        record.check(RECORDED_AGENTS)
        if len(images_rgb) != RECORDED_AGENTS:
            raise DataError(f"{self.path}: a pair holds two images (sensor 1, sensor 2), got {len(images_rgb)}")
        images = tuple(check_image(image, f"sensor {a} image") for a, image in enumerate(images_rgb, start=1))
        if images[0].shape != images[1].shape:
            raise DataError(
                f"{self.path}: sensor 1 image is {images[0].shape}, sensor 2 image is {images[1].shape}: "
                "the images of a dataset have one size"
            )
        self.trial.dataset.check_frame_shape(images[0].shape, "the pair's images")
        self._sink.put(images, record)
        self._count += 1

    def commit(
        self, *, mm_per_count: tuple[float | None, ...] = (None, None), source: _labels.SlipSource | None = None,
        settings: _labels.TargetSettings | None = None,
    ) -> Path:
        """Finish a complete sub-trial: wait for its pairs, label it by the rule (`gripkit.dataset.labels`: S = the
        widest measured opening of the active gripper over its opening steps, every one of which held; the
        targets by `settings`, the default rule unless given, with each agent's gripper count), write
        frames.json, rename it into place."""
        if self._done:
            raise DataError(f"{self.path}: sub-trial {self.index} is already closed")
        records = self._sink.close()
        if self._sink.error is not None:
            raise self._sink.error
        material = self.trial.record.material
        active = [r.measured_opening_mm[self.active_agent - 1] for r in records]
        if material == _labels.EMPTY_MATERIAL:
            wanted = self.trial.dataset.protocol.pairs_per_sub_trial
            if len(records) != wanted:
                raise DataError(
                    f"{self.path}: sub-trial {self.index} has {len(records)} pairs, the protocol records {wanted}; "
                    "abort it instead"
                )
            slip_opening, folder_mm = None, _labels.slippage_opening_mm(active[-1])
        else:
            phases = [r.opening_phase for r in records]
            opening_steps = phases.count(_labels.FramePhase.OPEN)
            if opening_steps < MIN_OPENING_STEPS or len(records) > MAX_PAIRS:
                raise DataError(
                    f"{self.path}: sub-trial {self.index} has {opening_steps} opening steps in {len(records)} pairs "
                    f"(at least {MIN_OPENING_STEPS} steps, at most {MAX_PAIRS} pairs); abort it instead"
                )
            slip_opening = folder_mm = _labels.observed_slip_opening_mm(active, phases)
        final = self.trial.path / complete_folder_name(self.index, folder_mm)
        frames = SubTrialRecord.complete(
            self.header, records, material, slip_opening, settings=settings or _labels.TargetSettings(),
            mm_per_count=tuple(mm_per_count), source=source,
        )
        write_json_atomic(self.path / FRAMES_FILE, frames.to_json())
        try:
            (self.path / JOURNAL_FILE).unlink()
            fsync_folder(self.path)
            if final.exists():
                raise FileExistsError(0, "already exists", str(final))
            os.rename(self.path, final)
            fsync_folder(self.trial.path)
        except OSError as exc:
            raise io_error(final, exc) from None
        self._done = True
        self.trial._closed_sub_trial(self, final.name, SubTrialStatus.COMPLETE)
        return final

    def abort(self, reason: str) -> Path | None:
        """Keep what was written as `sub_k_interrupted/`; best effort, never raises (it runs while failing).

        Returns the folder the pairs are in, or None if nothing could be kept.
        """
        if self._done:
            return None
        self._done = True
        records = self._sink.close()
        reason = " ".join(str(reason).split())
        if self._sink.error is not None and str(self._sink.error) not in reason:
            reason = f"{reason} ({self._sink.error})"
        folder = self.path
        frames = SubTrialRecord.interrupted(self.header, records, reason)
        with contextlib.suppress(OSError, DataError):
            write_json_atomic(self.path / FRAMES_FILE, frames.to_json())
            (self.path / JOURNAL_FILE).unlink()
        with contextlib.suppress(OSError):
            target = free_interrupted_name(self.trial.path, self.index)
            os.rename(self.path, target)
            fsync_folder(self.trial.path)
            folder = target
        self.trial._closed_sub_trial(self, folder.name, SubTrialStatus.INTERRUPTED)
        return folder if folder.exists() else None

    def close(self) -> None:
        """Stop without committing or aborting: every queued pair is written and journalled, and the folder
        stays `.sub_k.partial/` for `--resume` to finalise (what a process leaves that exits mid-sub-trial)."""
        self._done = True
        self._sink.close()


class TrialWriter:
    """One trial: its folder, trial.json, reference images and sub-trials, in the protocol's order."""

    def __init__(self, dataset: TrialOwner, record: TrialRecord) -> None:
        self.dataset = dataset
        self.record = record
        self.number = record.trial
        self.name = record.name
        self.path = dataset.root / self.name
        self._open_sub: SubTrialWriter | None = None
        self._finished = False

    @property
    def meta(self) -> dict[str, Any]:
        """trial.json as it stands (a copy: the writer changes the trial through its methods only)."""
        return self.record.to_json()

    def write_reference(self, agent: int, image_rgb: np.ndarray) -> Path:
        """Store a sensor's no-contact reference frame of this trial as reference_<agent>.png."""
        self._check_open()
        if agent not in (1, 2):
            raise DataError(f"{self.path}: agent must be 1 or 2, got {agent!r}")
        image = check_image(image_rgb, f"reference image of sensor {agent}")
        self.dataset.check_frame_shape(image.shape, f"reference image of sensor {agent}")
        path = self.path / reference_file_name(agent)
        write_atomic(path, encode_png(image))
        self.record = replace(self.record, reference_images=tuple(sorted({*self.record.reference_images, path.name})))
        return path

    def begin_sub_trial(self, index: int, active_agent: int, slip_opening_mm: float) -> SubTrialWriter:
        """Start sub-trial `index` (1-based, in order) with `active_agent` opening toward `slip_opening_mm`."""
        self._check_open()
        if self._open_sub is not None:
            raise DataError(f"{self.path}: sub-trial {self._open_sub.index} is still open")
        expected = len(self.record.sub_trials) + 1
        if index != expected or index > self.dataset.protocol.sub_trials:
            raise DataError(
                f"{self.path}: sub-trial {index} out of order, expected {expected} of "
                f"{self.dataset.protocol.sub_trials}"
            )
        if active_agent not in (1, 2):
            raise DataError(f"{self.path}: active agent must be 1 or 2, got {active_agent!r}")
        if not math.isfinite(slip_opening_mm):
            raise DataError(f"{self.path}: slip_opening_mm must be finite, got {slip_opening_mm}")
        self._open_sub = SubTrialWriter(self, index, active_agent, slip_opening_mm)
        return self._open_sub

    def finish(self, status: TrialStatus | str, interruption: str | None = None) -> None:
        """End the trial ("complete" or "interrupted"): write trial.json, then the dataset's index."""
        if self._finished:
            raise DataError(f"{self.path}: trial already finished")
        self.dataset.check_open()
        if status not in (TrialStatus.COMPLETE, TrialStatus.INTERRUPTED):
            raise DataError(f"{self.path}: status must be 'complete' or 'interrupted', got {status!r}")
        status = TrialStatus(status)
        reason = None if interruption is None else " ".join(str(interruption).split())
        if status == TrialStatus.COMPLETE:
            done = [s for s in self.record.sub_trials if s.status == SubTrialStatus.COMPLETE]
            if self._open_sub is not None or len(done) != self.dataset.protocol.sub_trials:
                raise DataError(
                    f"{self.path}: cannot finish complete with {len(done)} of "
                    f"{self.dataset.protocol.sub_trials} sub-trials done; finish it interrupted"
                )
        else:
            if self._open_sub is not None:
                self._open_sub.abort(reason or "trial interrupted")
            # A Ctrl-C can land between a sub-trial folder's creation and its writer's return (or mid-commit):
            # whatever it left is finalised here, so the folders and trial.json agree without a --resume.
            with contextlib.suppress(OSError, DataError):
                self.record = replace(self.record, sub_trials=finalise_sub_trials(self.path))
        finished = replace(self.record, status=status, interruption=reason, ended=Timestamp.now(self.dataset.clock))
        write_json_atomic(self.path / TRIAL_FILE, finished.to_json())  # on failure the trial stays open for a retry
        self.record = finished
        self._finished = True
        self.dataset._trial_finished(self)

    def close(self) -> None:
        """Stop an unfinished trial where it stands (its sub-trial in flight keeps its queued pairs); trial.json
        stays "in_progress" for `--resume` to finalise."""
        if self._open_sub is not None:
            self._open_sub.close()
            self._open_sub = None

    def _check_open(self) -> None:
        if self._finished:
            raise DataError(f"{self.path}: trial already finished")
        self.dataset.check_open()

    def _closed_sub_trial(self, sub: SubTrialWriter, folder: str, status: SubTrialStatus) -> None:
        self._open_sub = None
        entry = SubTrialEntry(index=sub.index, folder=folder, active_agent=sub.active_agent, status=status)
        self.record = replace(self.record, sub_trials=(*self.record.sub_trials, entry))
