"""The dataset's typed records against the files the writer writes, and the writer's hold on the dataset lock."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

import numpy as np
import pytest

from gripkit.dataset import DatasetWriter, SubTrialHeader, SubTrialRecord, TrialRecord, open_dataset, read_journal
from gripkit.dataset.fsio import json_bytes
from gripkit.dataset.labels import PAPER_TARGETS, SlipSource, TargetSettings
from gripkit.dataset.validate import validate_dataset
from gripkit.errors import DataError
from tests.dataset_builder import RIG, begin, commit_sub_trial, record, small_protocol, write_sub_trial, write_trial


@pytest.fixture
def protocol(tmp_path: Path):
    return small_protocol(tmp_path, pairs=5)


def _lock_is_free(root: Path) -> bool:
    """What another process would find: flock belongs to an open file, so a fresh open here is refused too."""
    fd = os.open(root / ".lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


def test_every_trial_and_frames_file_the_writer_writes_round_trips_to_the_same_bytes(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    with DatasetWriter.create(root, rig=RIG, protocol=protocol) as writer:
        write_trial(writer, "wood", seed=1)
        write_trial(writer, "empty", seed=2)
        trial = begin(writer, "foam", seed=3)
        rng = np.random.default_rng(3)
        commit_sub_trial(trial, write_sub_trial(trial, 1, rng))
        write_sub_trial(trial, 2, rng, pairs=2).abort("interrupted by the user (Ctrl-C)")
        trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
        write_sub_trial(begin(writer, "wood", seed=4), 1, rng, pairs=3)  # left in flight
    header, frames = read_journal(root / "trial_004" / ".sub_1.partial" / "frames.jsonl")
    assert header is not None and SubTrialHeader.from_json(header).to_json() == header and len(frames) == 3
    DatasetWriter.resume(root, rig=RIG, protocol=protocol).close()  # recovery writes its own trial/frames files

    trial_files = sorted(root.glob("trial_*/trial.json"))
    frames_files = sorted(root.glob("trial_*/sub_*/frames.json"))
    assert len(trial_files) == 4 and len(frames_files) == 11
    for path in trial_files:
        assert json_bytes(TrialRecord.from_json(json.loads(path.read_bytes())).to_json()) == path.read_bytes(), path
    for path in frames_files:
        assert json_bytes(SubTrialRecord.from_json(json.loads(path.read_bytes())).to_json()) == path.read_bytes(), path

    read = {t.name: TrialRecord.from_json(json.loads((t.path / "trial.json").read_text()))
            for t in open_dataset(root).trials()}
    assert [read[n].status for n in sorted(read)] == ["complete", "complete", "interrupted", "interrupted"]
    assert read["trial_004"].interruption == "the collection was killed while this trial was in progress"
    assert [(s.folder, s.status) for s in read["trial_004"].sub_trials] == [("sub_1_interrupted", "interrupted")]
    assert read["trial_001"].ended is not None and read["trial_004"].ended is None


def test_a_complete_sub_trial_record_carries_labels_rule_and_targets_an_interrupted_one_none() -> None:
    header = SubTrialHeader(sub_trial=2, active_agent=2, slip_opening_mm=19.5)
    frames = [record(k, (18.7, 18.7 + 0.2 * k), active=2, material="wood", slip_opening_mm=19.5) for k in range(5)]
    counts = (0.4, 0.35)
    complete = SubTrialRecord.complete(header, frames, "wood", 19.5, settings=TargetSettings(),
                                       mm_per_count=counts, source=SlipSource.WORLD).to_json()
    assert list(complete) == ["sub_trial", "active_agent", "stationary_agent", "slip_opening_mm", "labels_mm",
                              "status", "interruption", "frames", "target_rule", "target_margin_counts",
                              "mm_per_count", "slip_opening_source"]
    assert (complete["stationary_agent"], complete["labels_mm"]) == (1, {"1": 19.5, "2": 19.5})
    assert (complete["target_rule"], complete["target_margin_counts"], complete["slip_opening_source"]) == (
        "margin", 2.0, "world")
    # each agent's target lies two of its own gripper's counts inside S
    assert [f["target_mm"] for f in complete["frames"]] == [[pytest.approx(18.7), pytest.approx(18.8)]] * 5
    paper = SubTrialRecord.complete(header, frames, "wood", 19.5, settings=PAPER_TARGETS, mm_per_count=counts,
                                    source=SlipSource.ROUTINE).to_json()
    assert [f["target_mm"] for f in paper["frames"]] == [[19.5, 19.5]] * 5 and paper["target_rule"] == "paper"
    empty = SubTrialRecord.complete(header, frames, "empty", None, settings=TargetSettings(), mm_per_count=counts,
                                    source=None).to_json()
    assert "mm_per_count" not in empty and "target_margin_counts" not in empty
    assert empty["labels_mm"] is None and empty["empty_target_displacement_mm"] == -1.5
    assert empty["frames"][4]["target_mm"] == pytest.approx([17.2, 18.0])
    stopped = SubTrialRecord.interrupted(header, frames[:2], "operator stopped").to_json()
    assert (stopped["status"], stopped["labels_mm"], stopped["interruption"]) == ("interrupted", None,
                                                                                 "operator stopped")
    assert "target_rule" not in stopped and all("target_mm" not in f for f in stopped["frames"])
    assert SubTrialRecord.from_json(json.loads(json.dumps(complete))).to_json() == complete
    assert SubTrialRecord.from_json(json.loads(json.dumps(complete))).target_settings == TargetSettings()


def test_records_refuse_a_malformed_file() -> None:
    header = {"sub_trial": 1, "active_agent": 1, "stationary_agent": 2, "slip_opening_mm": 19.5}
    with pytest.raises(KeyError):
        SubTrialRecord.from_json({**header, "status": "interrupted", "interruption": None, "frames": []})
    with pytest.raises(TypeError, match="expected an integer, got '1'"):
        SubTrialHeader.from_json({**header, "sub_trial": "1"})
    with pytest.raises(TypeError, match="labels_mm must be an object or null"):
        SubTrialRecord.from_json({**header, "labels_mm": [19.5, 19.5], "status": "complete", "interruption": None,
                                  "frames": []})


def test_a_resume_refuses_a_malformed_trial_file_naming_it(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    with DatasetWriter.create(root, rig=RIG, protocol=protocol) as writer:
        write_trial(writer)
    path = root / "trial_001" / "trial.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "seed": "one"}))
    with pytest.raises(DataError, match=r"trial_001/trial\.json: malformed trial description \(TypeError: "):
        DatasetWriter.resume(root, rig=RIG, protocol=protocol)
    assert _lock_is_free(root)  # a failed resume gives the lock back


def test_the_writer_holds_the_lock_until_its_block_ends(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    with DatasetWriter.create(root, rig=RIG, protocol=protocol) as writer:
        assert not _lock_is_free(root) and not writer.closed
        write_trial(writer)
    assert _lock_is_free(root) and writer.closed
    with pytest.raises(DataError, match="the dataset writer is closed"):
        begin(writer)
    writer.close()  # twice is harmless
    again = DatasetWriter.resume(root, rig=RIG, protocol=protocol)
    assert not _lock_is_free(root) and again.next_trial_number == 2
    again.close()
    assert _lock_is_free(root)


def test_an_exception_in_the_block_releases_the_lock_and_keeps_the_pairs_for_resume(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError, match="the rig faulted"):
        with DatasetWriter.create(root, rig=RIG, protocol=protocol) as writer:
            write_trial(writer, seed=1)
            sub = write_sub_trial(begin(writer, seed=2), 1, np.random.default_rng(2), pairs=3)
            raise RuntimeError("the rig faulted")  # nothing aborts the sub-trial or finishes the trial
    assert _lock_is_free(root)
    with pytest.raises(DataError, match="sub-trial 1 is already closed"):
        sub.commit()
    assert len(read_journal(sub.path / "frames.jsonl")[1]) == 3  # every queued pair was written
    assert validate_dataset(root) == []
    DatasetWriter.resume(root, rig=RIG, protocol=protocol).close()
    trial = open_dataset(root).trial(2)
    assert trial.status == "interrupted"
    assert [(s.folder, len(s.frames)) for s in trial.sub_trials()] == [("sub_1_interrupted", 3)]
    assert validate_dataset(root) == []


def test_writers_of_one_process_share_the_lock_until_the_last_closes(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    first = DatasetWriter.create(root, rig=RIG, protocol=protocol)
    second = DatasetWriter.resume(root, rig=RIG, protocol=protocol)
    first.close()
    assert not _lock_is_free(root)
    second.close()
    assert _lock_is_free(root)
