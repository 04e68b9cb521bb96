"""What a dataset folder holds on disk, by name: trial numbers, sub-trial folders in index order, unfinished
sub-trials, and a free name for an interrupted one. Reads directory listings only, never file contents."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from gripkit.dataset.names import (
    COMPLETE_SUB,
    FRAMES_FILE,
    INTERRUPTED_SUB,
    PARTIAL_SUB,
    PARTIAL_TRIAL,
    TRIAL_NAME,
    interrupted_folder_name,
    sub_trial_index,
)


def trial_numbers_on_disk(root: Path) -> set[int]:
    """Numbers of the trial folders, placed or still staged as `.trial_NNN.partial`."""
    numbers = set()
    for entry in root.iterdir():
        match = TRIAL_NAME.match(entry.name) or PARTIAL_TRIAL.match(entry.name)
        if match and entry.is_dir():
            numbers.add(int(match.group(1)))
    return numbers


def sub_trial_folders(trial_path: Path, *, partial: bool = False) -> list[Path]:
    """Sub-trial folders of a trial, complete and interrupted (and `.partial` ones if asked), by index."""
    pattern = (COMPLETE_SUB, INTERRUPTED_SUB, PARTIAL_SUB) if partial else (COMPLETE_SUB, INTERRUPTED_SUB)
    folders = [e for e in trial_path.iterdir() if e.is_dir() and any(p.match(e.name) for p in pattern)]
    return sorted(folders, key=lambda p: (sub_trial_index(p.name) or 0, p.name))


def unfinished_sub_trials(trial_path: Path) -> Iterator[Path]:
    """Partial sub-trial folders, and interrupted ones whose frames.json could not be written (full disk)."""
    for entry in sorted(trial_path.iterdir()):
        if PARTIAL_SUB.match(entry.name) or (
            INTERRUPTED_SUB.match(entry.name) and not (entry / FRAMES_FILE).exists()
        ):
            yield entry


def free_interrupted_name(trial_path: Path, index: int) -> Path:
    """`sub_k_interrupted`, or `sub_k_interrupted_2`, `_3` ... if a stopped retry of sub-trial k is there."""
    target = trial_path / interrupted_folder_name(index)
    copy = 2
    while target.exists():
        target = trial_path / f"{interrupted_folder_name(index)}_{copy}"
        copy += 1
    return target
