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

from gripkit.dataset.frame_record import FrameRecord, frame_file_name
from gripkit.dataset.fsio import fsync_dir, read_json, read_json_object, write_atomic, write_json_atomic
from gripkit.dataset.journal import read_journal
from gripkit.dataset.labels import SLIP_TOLERANCE_MM, expected_slip
from gripkit.dataset.names import (
    COMPLETE_SUB,
    DATASET_FILE,
    DISCARDED,
    FORMAT,
    FRAMES_FILE,
    INTERRUPTED_SUB,
    JOURNAL_FILE,
    LOCK_FILE,
    MAX_PAIRS,
    MIN_OPENING_STEPS,
    PARTIAL_SUB,
    PARTIAL_TRIAL,
    READABLE_VERSIONS,
    RECORDED_AGENTS,
    TRIAL_FILE,
    TRIAL_NAME,
    TRIAL_STATUSES,
    VERSION,
    SubTrialKind,
    SubTrialStatus,
    TrialStatus,
    complete_folder_name,
    interrupted_folder_name,
    partial_folder_name,
    reference_file_name,
    trial_folder_name,
)
from gripkit.dataset.opening import open_dataset
from gripkit.dataset.png import encode_png, load_png
from gripkit.dataset.reader import Dataset, SubTrial, Trial, labels_note
from gripkit.dataset.records import IndexEntry, SubTrialEntry, SubTrialHeader, SubTrialRecord, Timestamp, TrialRecord
from gripkit.dataset.rigcheck import rig_difference
from gripkit.dataset.trial_writer import SubTrialWriter, TrialWriter
from gripkit.dataset.writer import DatasetWriter, check_destination

__all__ = [
    "COMPLETE_SUB", "DATASET_FILE", "DISCARDED", "FORMAT", "FRAMES_FILE", "INTERRUPTED_SUB", "JOURNAL_FILE",
    "LOCK_FILE", "MAX_PAIRS", "MIN_OPENING_STEPS", "PARTIAL_SUB", "PARTIAL_TRIAL", "READABLE_VERSIONS",
    "RECORDED_AGENTS",
    "SLIP_TOLERANCE_MM", "TRIAL_FILE", "TRIAL_NAME", "TRIAL_STATUSES", "VERSION", "Dataset", "DatasetWriter",
    "FrameRecord", "IndexEntry", "SubTrial", "SubTrialEntry", "SubTrialHeader", "SubTrialRecord", "SubTrialWriter",
    "SubTrialKind", "SubTrialStatus", "TrialStatus",
    "Timestamp", "Trial", "TrialRecord", "TrialWriter", "check_destination", "complete_folder_name", "encode_png",
    "expected_slip", "frame_file_name", "fsync_dir", "interrupted_folder_name", "labels_note", "load_png",
    "open_dataset", "partial_folder_name", "read_journal", "read_json", "read_json_object", "reference_file_name",
    "rig_difference", "trial_folder_name", "write_atomic", "write_json_atomic",
]
