"""The names of the dataset folder: format identity, file names, and the folder-name patterns of trials and
sub-trials (complete, interrupted, in flight). Pure: nothing here touches the disk."""

from __future__ import annotations

import re
from enum import StrEnum

FORMAT = "gripkit-slippage"
RECORDED_AGENTS = 2
"""How many agents the writer records (the bi-manual rig); an imported dataset may have one
(`gripkit.collect.letac.reader`). Not `gripkit.drivers.agents.AGENTS`, the agents' numbers (1, 2)."""
VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
"""Format 1 stored each gripper's own final opening as its label, format 2 the slippage opening S as every
frame's target; both are read and relabelled by the rule. Format 3 records each frame's phase, the rule's
margin, the grippers' counts and how S was observed."""

MIN_OPENING_STEPS = 2
"""Format 3: a complete slip sub-trial opens in at least this many recorded steps (its slippage opening is the
widest of them)."""
MAX_PAIRS = 200
"""Format 3: pairs a sub-trial may hold: its opening steps, the light-contact frames of the grasp, those past slip."""

DATASET_FILE = "dataset.json"
TRIAL_FILE = "trial.json"
FRAMES_FILE = "frames.json"
JOURNAL_FILE = "frames.jsonl"
LOCK_FILE = ".lock"


class TrialStatus(StrEnum):
    """A trial's status in trial.json and the index (str-valued: the files hold the value)."""

    IN_PROGRESS = "in_progress"
    """Being recorded, or left so by a killed run until `--resume` finalises it."""
    COMPLETE = "complete"
    INTERRUPTED = "interrupted"
    DISCARDED = "discarded"
    """A complete trial the operator rejected (`collect`'s keep / discard / redo): kept on disk with its note,
    never deleted, and left out of training, packs and exports as an interrupted one is."""


class SubTrialStatus(StrEnum):
    """A sub-trial's status in frames.json and trial.json; its folder name says the same."""

    COMPLETE = "complete"
    INTERRUPTED = "interrupted"


class SubTrialKind(StrEnum):
    """What a sub-trial folder is by its name: complete, interrupted, or `.sub_k.partial` (in flight when killed)."""

    COMPLETE = "complete"
    INTERRUPTED = "interrupted"
    PARTIAL = "partial"


TRIAL_STATUSES = tuple(TrialStatus)
DISCARDED = TrialStatus.DISCARDED

TRIAL_NAME = re.compile(r"^trial_(\d{3,})$")
COMPLETE_SUB = re.compile(r"^sub_(\d+)_slip_(-?\d+\.\d\d)mm$")
INTERRUPTED_SUB = re.compile(r"^sub_(\d+)_interrupted(?:_(\d+))?$")
PARTIAL_SUB = re.compile(r"^\.sub_(\d+)\.partial$")
PARTIAL_TRIAL = re.compile(r"^\.trial_(\d{3,})\.partial$")


def trial_folder_name(number: int) -> str:
    """trial_001, trial_002, ...: numbered across the whole dataset (3 digits, more if needed)."""
    return f"trial_{number:03d}"


def partial_trial_folder_name(number: int) -> str:
    """Where a trial's folder is staged until its first trial.json is in it."""
    return f".{trial_folder_name(number)}.partial"


def complete_folder_name(index: int, slip_label_mm: float) -> str:
    """A complete sub-trial: its index (1-based) and its measured slippage opening S (2 decimals)."""
    return f"sub_{index}_slip_{slip_label_mm:.2f}mm"


def interrupted_folder_name(index: int) -> str:
    return f"sub_{index}_interrupted"


def partial_folder_name(index: int) -> str:
    """A sub-trial in flight (or killed): PNGs and the journal."""
    return f".sub_{index}.partial"


def reference_file_name(agent: int) -> str:
    """Sensor `agent`'s no-contact reference frame of a trial."""
    return f"reference_{agent}.png"


def trial_number(name: str) -> int | None:
    """The number of a trial folder name, None for any other name."""
    match = TRIAL_NAME.match(name)
    return int(match.group(1)) if match else None


def sub_trial_index(name: str) -> int | None:
    """The index of a sub-trial folder name (complete, interrupted or partial), None for any other name."""
    match = COMPLETE_SUB.match(name) or INTERRUPTED_SUB.match(name) or PARTIAL_SUB.match(name)
    return int(match.group(1)) if match else None
