"""The dataset format, its one home (format 3; formats 1 and 2 read back and relabelled): what is recorded, the
writer (the only code that writes a dataset folder), the readers, the validator and the packs. It imports nothing
of collection, control or simulation; they import it. The layout is in the README ("Dataset format"); the
fields of each JSON file are set by its record in `records`.

    names, folders     folder and file names, and what is on disk by name
    records            trial.json, frames.json, the journal header, the index: typed, to and from JSON
    protocol           the routine and the material presets a dataset records, read from their TOML files
    labels, target_rule    the target rule and the slippage opening
    frame_record, frame_check  what is recorded with each frame; the one check of a frame's content
    fsio, png, journal durable writes and JSON reads, lossless PNG, the sub-trial journal
    sink               a sub-trial's background pair writer (its own encoder threads)
    lock               the dataset's writer lock
    writer, trial_writer   DatasetWriter (a context manager holding the lock), TrialWriter, SubTrialWriter
    recovery           finalising what a killed run left
    reader, packed, opening   Dataset, Trial, SubTrial from a folder or an `.h5` pack; open_dataset for either
    pack               writing a pack
    split              split by trial (training and the exports)
    rigcheck           the recorded rig: checks and differences
    validate/          the dataset checked as a whole
"""

from __future__ import annotations

import importlib
from typing import Any

_HOMES = {
    **dict.fromkeys(("FrameRecord", "frame_file_name"), "frame_record"),
    **dict.fromkeys(("read_json", "read_json_object", "write_atomic", "write_json_atomic"), "fsio"),
    **dict.fromkeys(("read_journal",), "journal"),
    **dict.fromkeys(("SLIP_TOLERANCE_MM", "expected_slip"), "labels"),
    **dict.fromkeys((
        "COMPLETE_SUB", "DATASET_FILE", "DISCARDED", "FORMAT", "FRAMES_FILE", "INTERRUPTED_SUB", "JOURNAL_FILE",
        "LOCK_FILE", "MAX_PAIRS", "MIN_OPENING_STEPS", "PARTIAL_SUB", "PARTIAL_TRIAL", "READABLE_VERSIONS",
        "RECORDED_AGENTS", "SubTrialKind", "SubTrialStatus", "TRIAL_FILE", "TRIAL_NAME", "TRIAL_STATUSES",
        "TrialStatus", "VERSION", "complete_folder_name", "interrupted_folder_name", "partial_folder_name",
        "reference_file_name", "trial_folder_name",
    ), "names"),
    **dict.fromkeys(("open_dataset",), "opening"),
    **dict.fromkeys(("encode_png", "load_png"), "png"),
    **dict.fromkeys(("Dataset", "SubTrial", "Trial", "labels_note"), "reader"),
    **dict.fromkeys((
        "IndexEntry", "SubTrialEntry", "SubTrialHeader", "SubTrialRecord", "Timestamp", "TrialRecord",
    ), "records"),
    **dict.fromkeys(("rig_difference",), "rigcheck"),
    **dict.fromkeys(("SubTrialWriter", "TrialWriter"), "trial_writer"),
    **dict.fromkeys(("DatasetWriter", "check_destination"), "writer"),
}
"""Each name the package offers, and the module that defines it: they load on first use, so that a light
module of the format (the target rule's names, which `--help` reads) does not load numpy and the writer."""

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'gripkit.dataset' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"gripkit.dataset.{home}"), name)
    globals()[name] = value
    return value

