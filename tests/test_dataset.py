"""The dataset writer and reader on real files: layout, names, labels, atomicity, kill -9, full disk, resume."""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gripkit.dataset import DatasetWriter, open_dataset
from gripkit.dataset.labels import PAPER_TARGETS, FramePhase, TargetRule, TargetSettings
from gripkit.dataset.validate import check_dataset, validate_dataset
from gripkit.errors import DataError, UsageError
from tests.dataset_builder import (
    RIG,
    begin,
    commit_sub_trial,
    downgrade_to_v1,
    downgrade_to_v2,
    fill_sub_trial,
    image,
    record,
    small_protocol,
    write_sub_trial,
    write_trial,
)

BUILDER = Path(__file__).with_name("dataset_builder.py")


@pytest.fixture
def protocol(tmp_path: Path):
    return small_protocol(tmp_path, pairs=5)


COUNT = 85.0 / 227


def new_writer(tmp_path: Path, protocol) -> DatasetWriter:
    return DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=protocol)


def test_trials_are_written_in_the_layout_and_read_back(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    names = [write_trial(writer, m, seed=i) for i, m in enumerate(("wood", "foam", "empty"), start=1)]
    assert names == ["trial_001", "trial_002", "trial_003"]
    root = tmp_path / "ds"
    meta = json.loads((root / "dataset.json").read_text())
    assert (meta["format"], meta["version"], meta["rig"], meta["protocol_sha256"]) == (
        "gripkit-slippage", 3, RIG, protocol.sha256)
    assert meta["trials"] == [
        {"name": n, "material": m, "status": "complete", "sub_trials": 4}
        for n, m in zip(names, ("wood", "foam", "empty"), strict=True)
    ]
    trial = json.loads((root / "trial_002" / "trial.json").read_text())
    assert trial["nominal"] == {"initial_width_mm": 21.5, "slip_opening_mm": 23.6}
    assert trial["first_active_agent"] == 2  # swapped from trial_001
    assert trial["reference_images"] == ["reference_1.png", "reference_2.png"]
    assert [s["folder"] for s in trial["sub_trials"]] == [f"sub_{k}_slip_23.50mm" for k in (1, 2, 3, 4)]
    assert [s["active_agent"] for s in trial["sub_trials"]] == [2, 1, 2, 1]

    frames = json.loads((root / "trial_002" / "sub_1_slip_23.50mm" / "frames.json").read_text())
    # Both agents' label is the sub-trial's observed slippage opening (the stationary one's too), every frame's
    # target both agents' S less the default margin of two gripper counts.
    assert (frames["active_agent"], frames["stationary_agent"], frames["labels_mm"]) == (2, 1, {"1": 23.5, "2": 23.5})
    assert (frames["target_rule"], frames["target_margin_counts"], frames["mm_per_count"]) == (
        "margin", 2.0, [COUNT, COUNT])
    assert frames["slip_opening_source"] == "routine" and "empty_target_displacement_mm" not in frames
    assert [f["target_mm"] for f in frames["frames"]] == [[23.5 - 2 * COUNT] * 2] * 5
    assert frames["frames"][3]["files"] == ["1_w21.80mm_f03.png", "2_w23.07mm_f03.png"]
    assert [f["phase"] for f in frames["frames"]] == ["open"] * 5
    assert [f["slip"] for f in frames["frames"]] == [[False, False]] * 5  # no frame past slip in these
    files = sorted(p.name for p in (root / "trial_002" / "sub_1_slip_23.50mm").iterdir())
    assert len(files) == 11 and files[-1] == "frames.json"

    dataset = open_dataset(root)
    assert [t.name for t in dataset.trials()] == names
    sub = dataset.trial("2").sub_trials()[0]
    assert (sub.index, sub.status, sub.active_agent, sub.labels_mm) == (1, "complete", 2, (23.5, 23.5))
    assert sub.measured_slip_opening_mm == 23.5 and dataset.agents == 2 and dataset.version == 3
    assert sub.targets_mm.dtype == np.float64 and sub.targets_mm.tolist() == [[23.5 - 2 * COUNT] * 2] * 5
    assert sub.targets_for(PAPER_TARGETS).tolist() == [[23.5, 23.5]] * 5
    assert sub.targets_for(TargetSettings(TargetRule.MARGIN, 1)).tolist() == [[23.5 - COUNT] * 2] * 5
    assert sub.frames[3].measured_opening_mm == pytest.approx((21.8, 23.075))
    info = dataset.info()
    assert info["materials"]["empty"] == {"in_progress": 0, "complete": 1, "interrupted": 0, "discarded": 0}
    assert info["pairs"] == {"complete": 60, "interrupted": 0} and info["bytes"] > 0
    assert validate_dataset(root) == []


def test_both_agents_target_the_slippage_opening_and_empty_targets_are_displacements(tmp_path: Path, protocol) -> None:
    """Frame 0 of consecutive sub-trials shows near-identical inputs: their targets must not swap between agents."""
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, "wood", seed=1)
    write_trial(writer, "empty", seed=2)
    dataset = open_dataset(tmp_path / "ds")
    for sub in dataset.trial(1).sub_trials():
        last = sub.frames[-1].measured_opening_mm[sub.active_agent - 1]
        assert sub.measured_slip_opening_mm == round(last, 2) == 19.5
        assert sub.labels_mm == (19.5, 19.5) and sub.targets_mm.tolist() == [[19.5 - 2 * COUNT] * 2] * 5
    for sub in dataset.trial(2).sub_trials():
        openings = np.array([r.measured_opening_mm for r in sub.frames])
        assert sub.labels_mm is None and sub.measured_slip_opening_mm is None
        assert sub.targets_mm.shape == (5, 2)
        np.testing.assert_array_equal(sub.targets_mm, openings - 1.5)
        assert len(set(map(tuple, sub.targets_mm))) == 5  # one target per opening, never one absolute value
    targets = dataset.trial(2).sub_trials()[0].targets_mm
    targets[:] = 0  # a copy: the reader's value stays the rule's
    assert dataset.trial(2).sub_trials()[0].targets_mm[0, 0] != 0


def test_a_format_1_folder_is_relabelled_on_load(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, "wood", seed=1)
    write_trial(writer, "empty", seed=2)
    trial = begin(writer, "wood", seed=3)
    write_sub_trial(trial, 1, np.random.default_rng(3), pairs=2).abort("interrupted by the user (Ctrl-C)")
    trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
    root = tmp_path / "ds"
    downgrade_to_v1(root)
    raw = json.loads(next((root / "trial_001").glob("sub_2_*/frames.json")).read_text())
    assert raw["labels_mm"] == {"1": 18.7, "2": 19.5} and "target_mm" not in raw["frames"][0]  # the old rule
    dataset = open_dataset(root)
    assert dataset.version == 1 and dataset.agents == 2
    second = dataset.trial(1).sub_trials()[1]
    assert second.active_agent == 2 and second.labels_mm == (19.5, 19.5)
    assert second.targets_mm.tolist() == [[19.5 - 2 * COUNT] * 2] * 5  # the default rule, the rig's counts
    empty = dataset.trial(2).sub_trials()[0]
    assert empty.labels_mm is None
    np.testing.assert_array_equal(empty.targets_mm, np.array([r.measured_opening_mm for r in empty.frames]) - 1.5)
    interrupted = dataset.trial(3).sub_trials()[0]
    assert interrupted.meta["labels_mm"] is not None  # format 1 stored the last openings of a stopped one
    assert (interrupted.labels_mm, interrupted.targets_mm) == (None, None)
    assert "relabelled on load" in dataset.info()["labels"]
    with pytest.raises(DataError, match=r"the dataset is format 1 \(the old labels\) and this gripkit writes format 3: "
                                        r"start a new dataset in another output folder"):
        DatasetWriter.resume(root, rig=RIG, protocol=protocol)


def test_a_format_2_folder_is_relabelled_inside_the_slippage_opening(tmp_path: Path, protocol) -> None:
    """Format 2 stored S as every target: read back, the targets follow the rule (S less the margin)."""
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, "wood", seed=1)
    root = tmp_path / "ds"
    downgrade_to_v2(root)
    raw = json.loads(next((root / "trial_001").glob("sub_2_*/frames.json")).read_text())
    assert raw["frames"][0]["target_mm"] == [19.5, 19.5] and "phase" not in raw["frames"][0]
    dataset = open_dataset(root)
    second = dataset.trial(1).sub_trials()[1]
    assert dataset.version == 2 and second.phases == [FramePhase.OPEN] * 5
    assert second.targets_mm.tolist() == [[19.5 - 2 * COUNT] * 2] * 5
    assert second.targets_for(PAPER_TARGETS).tolist() == [[19.5, 19.5]] * 5
    assert "format 2, relabelled on load" in dataset.info()["labels"]
    assert validate_dataset(root) == []


def test_images_are_lossless_rgb(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    trial = begin(writer)
    rng = np.random.default_rng(3)
    reference = image(rng, 1, 0)
    trial.write_reference(1, reference)
    sub = trial.begin_sub_trial(1, 1, trial.meta["slip_opening_mm"])
    sent = []
    for frame in range(5):
        pair = (rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), image(rng, 2, frame))
        pair[0][0, 0] = (255, 0, 0)  # a pure red pixel must stay red (RGB in, RGB out)
        sent.append((pair[0].copy(), pair[1].copy()))
        sub.add_pair(pair, record(frame, (18.0 + frame, 18.0), active=1, material="wood", slip_opening_mm=40))
        pair[0][:], pair[1][:] = 0, 0  # the caller may reuse its buffers as soon as add_pair returns
    sub.commit()
    read = open_dataset(tmp_path / "ds").trial("trial_001")
    assert np.array_equal(read.load_reference(1), reference)
    written = read.sub_trials()[0]
    for frame, (first, second) in enumerate(sent):
        one, two = written.load_images(frame)
        assert one[0, 0].tolist() == [255, 0, 0]
        assert np.array_equal(one, first) and np.array_equal(two, second)
    with pytest.raises(DataError, match="no frame 9"):
        written.load_images(9)


def test_trial_lookup_by_name_number_and_near_matches(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    for seed in (1, 2):
        write_trial(writer, seed=seed)
    dataset = open_dataset(tmp_path / "ds")
    assert {dataset.trial(n).name for n in ("trial_002", "002", "2", 2)} == {"trial_002"}
    with pytest.raises(DataError, match=r"no trial 'tril_002' \(trials: trial_001\.\.trial_002\); near: trial_002"):
        dataset.trial("tril_002")
    with pytest.raises(DataError, match=r"no trial '7'"):
        dataset.trial("7")


def test_open_dataset_refuses_missing_or_foreign_folders(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such dataset folder"):
        open_dataset(tmp_path / "none")
    with pytest.raises(DataError, match=r"not a gripkit dataset \(no dataset\.json\)"):
        open_dataset(tmp_path)
    (tmp_path / "dataset.json").write_text('{"format": "other"}')
    with pytest.raises(DataError, match="format 'other', expected 'gripkit-slippage'"):
        open_dataset(tmp_path)
    (tmp_path / "dataset.json").write_text('{"format": "gripkit-slippage", "version": 9, "trials": []}')
    with pytest.raises(DataError, match="dataset format version 9, this gripkit reads 1, 2 and 3"):
        open_dataset(tmp_path)
    (tmp_path / "dataset.json").write_text("{broken")
    with pytest.raises(DataError, match=r"dataset\.json: broken JSON \(.* at line 1 column 2\)"):
        open_dataset(tmp_path)


def test_create_refuses_an_existing_dataset_or_a_busy_folder(tmp_path: Path, protocol) -> None:
    write_trial(new_writer(tmp_path, protocol))
    with pytest.raises(UsageError, match="already a dataset; continue it by resuming or choose another output folder"):
        DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=protocol)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(UsageError, match="exists and is not empty"):
        DatasetWriter.create(tmp_path / "other", rig=RIG, protocol=protocol)
    with pytest.raises(DataError, match="must list two agents"):
        DatasetWriter.create(tmp_path / "third", rig={"agents": []}, protocol=protocol)


def test_resume_refuses_another_protocol_or_rig(tmp_path: Path, protocol) -> None:
    root = tmp_path / "ds"
    write_trial(new_writer(tmp_path, protocol))
    other = small_protocol(tmp_path / "..", pairs=6)
    with pytest.raises(DataError, match=r"protocol differs: the dataset was recorded with 'slippage' v2 \(sha256"):
        DatasetWriter.resume(root, rig=RIG, protocol=other)
    serial = copy.deepcopy(RIG)
    serial["agents"][1]["sensor"]["serial"] = "OTHER"
    with pytest.raises(DataError, match="rig differs .*: agent 2 sensor serial is 'OTHER' here, 'SIM-S2' in the"):
        DatasetWriter.resume(root, rig=serial, protocol=protocol)
    model = copy.deepcopy(RIG)
    model["agents"][0]["gripper"]["model"] = "2F-140"
    with pytest.raises(DataError, match="agent 1 gripper model is '2F-140' here, '2F-85'"):
        DatasetWriter.resume(root, rig=model, protocol=protocol)
    swapped = {**RIG, "agents": RIG["agents"][::-1]}
    with pytest.raises(DataError, match="agent order differs: agents 1 and 2 are swapped"):
        DatasetWriter.resume(root, rig=swapped, protocol=protocol)
    with pytest.raises(DataError, match="recorded on a simulated rig, this one is real"):
        DatasetWriter.resume(root, rig={**RIG, "simulated": False}, protocol=protocol)
    with pytest.raises(UsageError, match="no dataset to resume"):
        DatasetWriter.resume(tmp_path / "none", rig=RIG, protocol=protocol)
    # Same protocol and rig (other names and limits do not matter): numbering and alternation continue.
    renamed = copy.deepcopy(RIG)
    renamed["agents"][0]["gripper"]["name"] = "/dev/ttyUSB3"
    writer = DatasetWriter.resume(root, rig=renamed, protocol=protocol)
    assert (writer.next_trial_number, writer.next_first_active_agent) == (2, 2)


def test_the_writer_refuses_what_would_make_an_inconsistent_dataset(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    trial = begin(writer)
    with pytest.raises(DataError, match="trial still open"):
        begin(writer)
    with pytest.raises(DataError, match="sub-trial 2 out of order, expected 1 of 4"):
        trial.begin_sub_trial(2, 2, 19.5)
    with pytest.raises(DataError, match="agent must be 1 or 2, got 3"):
        trial.write_reference(3, image(np.random.default_rng(0), 1, 0))
    sub = trial.begin_sub_trial(1, 1, 19.5)
    with pytest.raises(DataError, match="sub-trial 1 is still open"):
        trial.begin_sub_trial(2, 2, 19.5)
    pair = (image(np.random.default_rng(0), 1, 0), image(np.random.default_rng(0), 2, 0))
    with pytest.raises(DataError, match="frame index 1 out of order, expected 0"):
        sub.add_pair(pair, record(1, (18.0, 18.0), active=1, material="wood", slip_opening_mm=19.5))
    with pytest.raises(DataError, match=r"sensor 2 image must be an RGB uint8 array \(H, W, 3\)"):
        sub.add_pair((pair[0], pair[1][..., 0]), record(0, (18.0, 18.0), active=1, material="wood",
                                                        slip_opening_mm=19.5))
    with pytest.raises(DataError, match=r"sensor 1 image is \(24, 64, 3\), sensor 2 image is \(48, 64, 3\)"):
        sub.add_pair((pair[0][:24], pair[1]), record(0, (18.0, 18.0), active=1, material="wood",
                                                    slip_opening_mm=19.5))
    trial.write_reference(1, pair[0])
    with pytest.raises(DataError, match=r"the pair's images is \(24, 64, 3\), the other images of this run are"):
        sub.add_pair((pair[0][:24], pair[1][:24]), record(0, (18.0, 18.0), active=1, material="wood",
                                                         slip_opening_mm=19.5))
    with pytest.raises(DataError, match="measured openings must be finite"):
        sub.add_pair(pair, record(0, (float("nan"), 18.0), active=1, material="wood", slip_opening_mm=19.5))
    sub.add_pair(pair, record(0, (18.0, 18.0), active=1, material="wood", slip_opening_mm=19.5))
    with pytest.raises(DataError, match=r"sub-trial 1 has 1 opening steps in 1 pairs \(at least 2 steps, at most "
                                        r"200 pairs\); abort it instead"):
        sub.commit()
    with pytest.raises(DataError, match="cannot finish complete with 0 of 4 sub-trials done"):
        trial.finish("complete")
    with pytest.raises(DataError, match="status must be 'complete' or 'interrupted'"):
        trial.finish("done")
    trial.finish("interrupted", "operator\nstopped")  # aborts the open sub-trial, keeping its pair
    assert json.loads((trial.path / "trial.json").read_text())["interruption"] == "operator stopped"
    assert [s.folder for s in open_dataset(writer.root).trial(1).sub_trials()] == ["sub_1_interrupted"]
    with pytest.raises(DataError, match="trial already finished"):
        trial.finish("interrupted")


def test_ctrl_c_keeps_the_sub_trial_in_flight_marked_interrupted(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, seed=1)
    trial = begin(writer, seed=2)
    rng = np.random.default_rng(2)
    for index in (1, 2):
        commit_sub_trial(trial, write_sub_trial(trial, index, rng))
    sub = write_sub_trial(trial, 3, rng, pairs=3)
    kept = sub.abort("interrupted by the user (Ctrl-C)")
    assert sub.abort("twice is harmless") is None
    trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
    assert kept is not None and kept.name == "sub_3_interrupted"
    names = sorted(p.name for p in trial.path.iterdir())
    assert names == ["sub_1_slip_19.50mm", "sub_2_slip_19.50mm", "sub_3_interrupted", "trial.json"]
    frames = json.loads((kept / "frames.json").read_text())
    assert frames["status"] == "interrupted" and len(frames["frames"]) == 3
    assert frames["interruption"] == "interrupted by the user (Ctrl-C)"
    assert not any(p.name.startswith("sub_3_slip") for p in trial.path.iterdir())
    report = check_dataset(writer.root)
    assert report.problems == [], report.problems
    assert any("interrupted" in n.what for n in report.notes)
    index = json.loads((writer.root / "dataset.json").read_text())["trials"]
    assert index[-1] == {"name": "trial_002", "material": "wood", "status": "interrupted", "sub_trials": 3}


def test_ctrl_c_while_a_sub_trial_folder_is_being_created_still_validates(
    tmp_path: Path, protocol, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ctrl-C is raised between any two bytecodes: here after `.sub_2.partial/` and its journal exist but
    before the sub-trial writer is returned, so the runner has nothing to abort. finish() must still leave
    folders and trial.json in agreement."""
    import gripkit.dataset.trial_writer as trial_writer_module

    writer = new_writer(tmp_path, protocol)
    trial = begin(writer)
    commit_sub_trial(trial, write_sub_trial(trial, 1, np.random.default_rng(1)))

    def ctrl_c(*_args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(trial_writer_module, "PairSink", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        trial.begin_sub_trial(2, 2, 19.5)
    assert (trial.path / ".sub_2.partial" / "frames.jsonl").is_file()
    trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
    assert sorted(p.name for p in trial.path.iterdir()) == ["sub_1_slip_19.50mm", "sub_2_interrupted", "trial.json"]
    assert [s["folder"] for s in json.loads((trial.path / "trial.json").read_text())["sub_trials"]] == [
        "sub_1_slip_19.50mm", "sub_2_interrupted"
    ]
    assert validate_dataset(writer.root) == []


def _hash_files(folders: list[Path]) -> dict[str, str]:
    return {
        str(p): hashlib.sha256(p.read_bytes()).hexdigest() for folder in folders for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _run_until(root: Path, resume: bool, stop_after: str) -> subprocess.Popen[str]:
    """Start the endless writer and SIGKILL it right after it reports `stop_after` (trial sub frame)."""
    args = [sys.executable, str(BUILDER), str(root)] + (["--resume"] if resume else [])
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.strip() == stop_after:
            break
    else:
        proc.wait()
        pytest.fail(f"writer ended before {stop_after!r}: {proc.stderr.read() if proc.stderr else ''}")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return proc


def test_kill_9_mid_sub_trial_then_resume_validates_clean(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    _run_until(root, resume=False, stop_after="trial_002 2 12")
    # Straight after the kill: leftovers are interrupted data, not problems.
    report = check_dataset(root)
    assert report.problems == [], report.problems
    assert any(".sub_2.partial" in n.path for n in report.notes)
    complete = [root / "trial_001", *sorted((root / "trial_002").glob("sub_1_slip_*"))]
    before = _hash_files(complete)

    writer_line = _run_until(root, resume=True, stop_after="trial_003 3 4")
    assert writer_line.returncode == -signal.SIGKILL
    trial_2 = open_dataset(root).trial(2)
    assert trial_2.status == "interrupted"
    subs = trial_2.sub_trials()
    assert [(s.folder, s.status) for s in subs] == [("sub_1_slip_19.50mm", "complete"), ("sub_2_interrupted",
                                                                                      "interrupted")]
    assert 1 <= len(subs[1].frames) <= 13  # every journalled pair kept, at most the pairs reported written
    assert [r.index for r in subs[1].frames] == list(range(len(subs[1].frames)))
    assert _hash_files(complete) == before  # resume never touches complete data

    # A second resume, in this process: finalises trial_003, continues numbering and alternation.
    protocol = small_protocol(tmp_path, pairs=25)
    writer = DatasetWriter.resume(root, rig=RIG, protocol=protocol)
    assert writer.next_trial_number == 4
    last_complete = max((t for t in open_dataset(root).trials() if t.status == "complete"), key=lambda t: t.number)
    assert writer.next_first_active_agent == 3 - last_complete.meta["first_active_agent"]
    write_trial(writer, seed=4)
    assert validate_dataset(root) == []
    for trial in open_dataset(root).trials():
        assert not any(p.name.endswith(".partial") for p in trial.path.iterdir())
        for sub in trial.sub_trials():
            complete_name = sub.folder.startswith(f"sub_{sub.index}_slip_")
            assert complete_name == (sub.status == "complete") and (len(sub.frames) == 25 or not complete_name)
    index = {t["name"]: t["status"] for t in json.loads((root / "dataset.json").read_text())["trials"]}
    assert index == {"trial_001": "complete", "trial_002": "interrupted", "trial_003": "interrupted",
                     "trial_004": "complete"}


def test_a_second_writer_on_the_same_dataset_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    proc = subprocess.Popen([sys.executable, str(BUILDER), str(root)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline()
        with pytest.raises(DataError, match="another collection is writing to this dataset"):
            DatasetWriter.resume(root, rig=RIG, protocol=small_protocol(tmp_path, pairs=25))
    finally:
        proc.kill()
        proc.wait()


def test_a_file_that_cannot_be_created_fails_the_sub_trial_and_keeps_the_rest(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, seed=1)
    before = _hash_files([writer.root / "trial_001"])
    trial = begin(writer, seed=2)
    sub = trial.begin_sub_trial(1, 2, trial.meta["slip_opening_mm"])
    rng = np.random.default_rng(0)
    blocker = sub.path / "1_w18.70mm_f03.png"
    blocker.mkdir()  # the file of frame 3 cannot be created
    for frame in range(5):
        try:
            sub.add_pair((image(rng, 1, frame), image(rng, 2, frame)),
                         record(frame, (18.7, 18.7 + frame * 0.1), active=2, material="wood", slip_opening_mm=19.5))
        except DataError:
            break
    with pytest.raises(DataError) as caught:
        sub.commit()
    message = str(caught.value)
    assert message == f"cannot write {blocker}: Is a directory"
    kept = sub.abort(message)
    trial.finish("interrupted", message)
    assert kept is not None and kept.name == "sub_1_interrupted"
    frames = json.loads((kept / "frames.json").read_text())
    assert [f["index"] for f in frames["frames"]] == [0, 1, 2] and message in frames["interruption"]
    (kept / blocker.name).rmdir()
    assert _hash_files([writer.root / "trial_001"]) == before
    assert validate_dataset(writer.root) == []


def test_an_index_that_cannot_be_rewritten_stays_the_old_one(tmp_path: Path, protocol) -> None:
    writer = new_writer(tmp_path, protocol)
    write_trial(writer, seed=1)
    old = (writer.root / "dataset.json").read_text()
    (writer.root / ".dataset.json.tmp").mkdir()  # the atomic write's temporary file cannot be created
    with pytest.raises(DataError, match=r"cannot write .*dataset\.json: Is a directory"):
        write_trial(writer, seed=2)
    assert (writer.root / "dataset.json").read_text() == old
    (writer.root / ".dataset.json.tmp").rmdir()
    report = check_dataset(writer.root)
    assert report.problems == [] and any("not in the trial index yet" in n.what for n in report.notes)
    DatasetWriter.resume(writer.root, rig=RIG, protocol=protocol)  # adds trial_002 (complete) to the index
    index = json.loads((writer.root / "dataset.json").read_text())["trials"]
    assert [(t["name"], t["status"]) for t in index] == [("trial_001", "complete"), ("trial_002", "complete")]


def test_full_disk_keeps_everything_written_and_fails_in_one_line(tiny_disk: Path, protocol) -> None:
    root = tiny_disk / "ds"
    writer = DatasetWriter.create(root, rig=RIG, protocol=protocol)
    written: list[str] = []
    error: DataError | None = None
    rng = np.random.default_rng(5)
    for seed in range(1, 1000):  # 2 MB holds a few trials of noisy images, never 1000
        trial = sub = None
        try:  # what the runner does: on a write error, keep what can be kept and mark it interrupted
            trial = begin(writer, seed=seed)
            for agent in (1, 2):
                trial.write_reference(agent, image(rng, agent, 0))
            for index in range(1, 5):
                sub = trial.begin_sub_trial(index, 1 + (index + trial.meta["first_active_agent"]) % 2,
                                            trial.meta["slip_opening_mm"])
                fill_sub_trial(trial, sub, rng)
                commit_sub_trial(trial, sub)
                sub = None
            trial.finish("complete")
            written.append(trial.name)
        except DataError as exc:
            error = exc
            if sub is not None:
                sub.abort(str(exc))
            if trial is not None:
                with contextlib.suppress(DataError):  # no room even for trial.json: resume finalises it
                    trial.finish("interrupted", str(exc))
            break
    assert error is not None and written, "the tiny disk never filled"
    assert "\n" not in str(error) and str(error).endswith("No space left on device")
    assert str(error).startswith(f"cannot write {root}")
    report = check_dataset(root)
    assert report.problems == [], report.problems
    assert [t.name for t in open_dataset(root).trials() if t.status == "complete"] == written


def test_memory_and_threads_stay_flat_over_many_sub_trials(tmp_path: Path, protocol) -> None:
    import threading

    writer = new_writer(tmp_path, protocol)
    write_trial(writer, seed=1)
    threads = threading.active_count()
    for seed in range(2, 8):
        write_trial(writer, seed=seed)
    assert threading.active_count() == threads  # each sub-trial's writer threads end at commit


def test_sigterm_style_exit_without_finish_leaves_resumable_data(tmp_path: Path, protocol) -> None:
    script = (
        "import sys; sys.path.insert(0, sys.argv[2])\n"
        "from pathlib import Path\n"
        "import numpy as np\n"
        "from dataset_builder import RIG, begin, small_protocol, write_sub_trial\n"
        "from gripkit.dataset import DatasetWriter\n"
        "p = small_protocol(Path(sys.argv[1]).parent, pairs=5)\n"
        "w = DatasetWriter.create(Path(sys.argv[1]), rig=RIG, protocol=p)\n"
        "t = begin(w)\n"
        "write_sub_trial(t, 1, np.random.default_rng(0), pairs=3)\n"
        "raise SystemExit(3)  # an exception nobody handled: no abort, no finish\n"
    )
    root = tmp_path / "ds"
    result = subprocess.run([sys.executable, "-c", script, str(root), str(BUILDER.parent)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 3, result.stderr
    assert validate_dataset(root) == []
    DatasetWriter.resume(root, rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    sub = open_dataset(root).trial(1).sub_trials()[0]
    assert (sub.folder, sub.status) == ("sub_1_interrupted", "interrupted")
    assert len(sub.frames) == 3  # pairs queued before the exit were still written
    assert validate_dataset(root) == []


def test_add_pair_returns_before_the_pair_is_on_disk(tmp_path: Path, protocol) -> None:
    """The caller never waits for PNG encoding: the pair is queued and written by the background thread."""
    writer = new_writer(tmp_path, protocol)
    trial = begin(writer)
    sub = trial.begin_sub_trial(1, 1, 19.5)
    big = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    sub.add_pair((big, big), record(0, (18.0, 18.0), active=1, material="wood", slip_opening_mm=19.5))
    deadline = time.monotonic() + 30
    while not (sub.path / "2_w18.00mm_f00.png").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert (sub.path / "2_w18.00mm_f00.png").exists()
    journal = (sub.path / "frames.jsonl").read_text().splitlines()
    assert json.loads(journal[0])["active_agent"] == 1


def test_a_kill_between_frames_json_and_the_rename_is_a_note_and_resumes_without_labels(
    tmp_path: Path, protocol
) -> None:
    """The commit writes the complete frames.json into `.sub_k.partial/`, drops the journal, then renames the
    folder: a kill -9 between the two leaves labels in a folder that is not complete. validate notes it; resume
    keeps the pairs as an interrupted sub-trial without labels."""
    writer = new_writer(tmp_path, protocol)
    write_trial(writer)
    writer.close()
    root = tmp_path / "ds"
    trial = root / "trial_001"
    (done,) = trial.glob("sub_4_slip_*")
    done.rename(trial / ".sub_4.partial")  # the state the kill leaves: frames.json with labels, no journal
    meta = json.loads((trial / "trial.json").read_text())
    listed = [sub for sub in meta["sub_trials"] if sub["index"] != 4]  # listed once renamed
    (trial / "trial.json").write_text(json.dumps({**meta, "status": "in_progress", "ended": None,
                                                  "sub_trials": listed}))
    index = json.loads((root / "dataset.json").read_text())
    index["trials"][0].update(status="in_progress", sub_trials=3)
    (root / "dataset.json").write_text(json.dumps(index))
    report = check_dataset(root)
    assert report.problems == [], report.problems
    assert any("killed while it was committed" in n.what for n in report.notes), report.notes
    DatasetWriter.resume(root, rig=RIG, protocol=protocol).close()
    subs = open_dataset(root).trial(1).sub_trials()
    assert [(s.folder, s.status) for s in subs][-1] == ("sub_4_interrupted", "interrupted")
    assert json.loads((trial / "sub_4_interrupted" / "frames.json").read_text())["labels_mm"] is None
    assert len(subs[-1].frames) == protocol.pairs_per_sub_trial  # every pair kept
    assert validate_dataset(root) == []
