"""Finalising what a killed run left (`--resume`, and a trial finished interrupted): temporary files removed,
a staged trial folder placed, `.sub_k.partial/` folders turned into `sub_k_interrupted/` keeping every
journalled pair (a pair whose journal line was never written is dropped), in-progress trials marked
interrupted, and missing trials added to the index. Complete data is never touched."""

from __future__ import annotations

import contextlib
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from gripkit.dataset.folders import (
    free_interrupted_name,
    sub_trial_folders,
    trial_numbers_on_disk,
    unfinished_sub_trials,
)
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import read_json_object, write_json_atomic
from gripkit.dataset.journal import read_journal
from gripkit.dataset.names import (
    COMPLETE_SUB,
    FRAMES_FILE,
    JOURNAL_FILE,
    PARTIAL_SUB,
    PARTIAL_TRIAL,
    TRIAL_FILE,
    SubTrialStatus,
    TrialStatus,
    reference_file_name,
    trial_folder_name,
)
from gripkit.dataset.records import (
    IndexEntry,
    SubTrialEntry,
    SubTrialHeader,
    SubTrialRecord,
    TrialRecord,
    with_index_entry,
)
from gripkit.errors import DataError
from gripkit.files.atomic import TEMPORARY_SUFFIX, fsync_folder, is_temporary

KILLED_TRIAL = "the collection was killed while this trial was in progress"
KILLED_SUB_TRIAL = "the collection was killed during this sub-trial"


def finalise_leftovers(root: Path, trials_index: list[Any]) -> tuple[list[Any], int | None]:
    """Turn what killed runs left in `root` into interrupted data; return dataset.json's trial index brought up
    to date (the caller writes it) and the first active agent of the last complete trial (None if none)."""
    remove_temporaries(root)
    for staging in sorted(root.iterdir()):
        match = PARTIAL_TRIAL.match(staging.name)
        if match and staging.is_dir():
            target = root / trial_folder_name(int(match.group(1)))
            if (staging / TRIAL_FILE).exists() and not target.exists():
                os.rename(staging, target)
            else:
                shutil.rmtree(staging)
            fsync_folder(root)
    last_complete_first_agent = None
    for number in sorted(trial_numbers_on_disk(root)):
        path = root / trial_folder_name(number)
        trial = read_trial_record(path)
        if trial.status == TrialStatus.IN_PROGRESS or any(unfinished_sub_trials(path)):
            trial = finalise_trial(path, trial)
        indexed = {t.get("name"): t for t in trials_index}.get(trial.name)
        if indexed is None or indexed.get("status") != trial.status:
            trials_index = with_index_entry(trials_index, IndexEntry.of(trial))
        if trial.status == TrialStatus.COMPLETE:
            last_complete_first_agent = trial.first_active_agent
    return trials_index, last_complete_first_agent


def read_trial_record(path: Path) -> TrialRecord:
    """The trial.json of the trial folder `path`, as the writer wrote it."""
    data = read_json_object(path / TRIAL_FILE, "a trial description")
    try:
        return TrialRecord.from_json(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path / TRIAL_FILE}: malformed trial description ({type(exc).__name__}: {exc})") from None


def remove_temporaries(root: Path) -> None:
    """Atomic writes that a kill interrupted leave `.NAME.tmp` files: the real file is still the old one."""
    for path in root.rglob(f".*{TEMPORARY_SUFFIX}"):
        if path.is_file() and is_temporary(path.name):
            path.unlink()


def finalise_trial(path: Path, trial: TrialRecord) -> TrialRecord:
    """Mark a trial that a killed run left in progress as interrupted, keeping every journalled pair; its
    trial.json is rewritten to list the sub-trial folders and reference images there are."""
    if trial.status == TrialStatus.IN_PROGRESS:
        trial = replace(trial, status=TrialStatus.INTERRUPTED, interruption=KILLED_TRIAL)
    trial = replace(
        trial,
        sub_trials=finalise_sub_trials(path),
        reference_images=tuple(sorted(
            reference_file_name(a) for a in (1, 2) if (path / reference_file_name(a)).exists()
        )),
    )
    write_json_atomic(path / TRIAL_FILE, trial.to_json())
    return trial


def finalise_sub_trials(trial_path: Path) -> tuple[SubTrialEntry, ...]:
    """Finalise the trial's unfinished sub-trial folders; return the sub_trials list its folders now make."""
    for folder in unfinished_sub_trials(trial_path):
        finalise_sub_trial(trial_path, folder)
    entries = []
    for folder in sub_trial_folders(trial_path):
        header = _parsed(folder / FRAMES_FILE, SubTrialHeader.from_json)
        status = SubTrialStatus.COMPLETE if COMPLETE_SUB.match(folder.name) else SubTrialStatus.INTERRUPTED
        entries.append(SubTrialEntry(index=header.sub_trial, folder=folder.name, active_agent=header.active_agent,
                                     status=status))
    return tuple(entries)


def finalise_sub_trial(trial_path: Path, folder: Path) -> None:
    """A journal becomes frames.json (status interrupted); files of the pair in flight are dropped."""
    raw_header, records = read_journal(folder / JOURNAL_FILE)
    header = None if raw_header is None else _header(folder / JOURNAL_FILE, raw_header)
    reason = KILLED_SUB_TRIAL
    if (folder / FRAMES_FILE).exists() and header is None:
        # Killed after frames.json was written but before the rename: its pairs are all there.
        written = _parsed(folder / FRAMES_FILE, SubTrialRecord.from_json)
        header, records = written.header, list(written.frames)
        reason = written.interruption or reason
    if header is None:
        shutil.rmtree(folder)  # killed before the header line: nothing was recorded
        fsync_folder(trial_path)
        return
    _drop_unjournalled_images(folder, records)
    # an interrupted sub-trial never reached a measured slippage opening: no labels
    write_json_atomic(folder / FRAMES_FILE, SubTrialRecord.interrupted(header, records, reason).to_json())
    with contextlib.suppress(FileNotFoundError):
        (folder / JOURNAL_FILE).unlink()
    fsync_folder(folder)
    if PARTIAL_SUB.match(folder.name):
        os.rename(folder, free_interrupted_name(trial_path, header.sub_trial))
    fsync_folder(trial_path)


def _drop_unjournalled_images(folder: Path, records: list[FrameRecord]) -> None:
    keep = {name for record in records for name in record.files}
    for entry in folder.iterdir():
        if entry.name.endswith(".png") and entry.name not in keep:
            entry.unlink()


def _header(path: Path, data: dict[str, Any]) -> SubTrialHeader:
    try:
        return SubTrialHeader.from_json(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: malformed header ({type(exc).__name__}: {exc})") from None


def _parsed(path: Path, parse: Any) -> Any:
    data = read_json_object(path, "a sub-trial description")
    try:
        return parse(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: malformed sub-trial description ({type(exc).__name__}: {exc})") from None
