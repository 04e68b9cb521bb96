"""The dataset folder (format 2; read back also format 1): its writer, the only code that writes there, its
reader, and the crash recovery between them. The layout is in the README ("Dataset format"); the fields of
each JSON file are set by its record in `records`.

    names, folders     folder and file names, and what is on disk by name
    records            trial.json, frames.json, the journal header, the index: typed, to and from JSON
    fsio, png, journal durable writes and JSON reads, lossless PNG, the sub-trial journal
    sink               a sub-trial's background pair writer (its own encoder threads)
    lock               the dataset's writer lock
    writer, trial_writer   DatasetWriter (a context manager holding the lock), TrialWriter, SubTrialWriter
    recovery           finalising what a killed run left
    reader             open_dataset, Dataset, Trial, SubTrial
    rigcheck           the recorded rig: checks and differences
"""

from ..frame_record import FrameRecord, frame_file_name
from ..labels import SLIP_TOLERANCE_MM, expected_slip
from .fsio import fsync_dir, read_json, read_json_object, write_atomic, write_json_atomic
from .journal import read_journal
from .names import (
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
from .png import encode_png, load_png
from .reader import Dataset, SubTrial, Trial, labels_note, open_dataset
from .records import IndexEntry, SubTrialEntry, SubTrialHeader, SubTrialRecord, Timestamp, TrialRecord
from .rigcheck import rig_difference
from .trial_writer import SubTrialWriter, TrialWriter
from .writer import DatasetWriter, check_destination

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
