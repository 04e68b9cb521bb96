"""Packing a real dataset into one HDF5 file: every array, label and attribute, read without the folders."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from gripkit.dataset import DatasetWriter, open_dataset
from gripkit.dataset.pack import pack_dataset, read_packed
from gripkit.errors import DataError
from tests.dataset_builder import (
    RIG,
    begin,
    commit_sub_trial,
    downgrade_to_v1,
    small_protocol,
    write_sub_trial,
    write_trial,
)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    write_trial(writer, "wood", seed=1)
    write_trial(writer, "foam", seed=2)
    trial = begin(writer, "wood", seed=3)  # a trial stopped in its second sub-trial
    commit_sub_trial(trial, write_sub_trial(trial, 1, np.random.default_rng(3)))
    sub = write_sub_trial(trial, 2, np.random.default_rng(4), pairs=3)
    sub.abort("gripper 2 fault 0x0E (overcurrent)")
    trial.finish("interrupted", "gripper 2 fault 0x0E (overcurrent)")
    return tmp_path / "ds"


def test_pack_holds_every_frame_label_and_metadata(root: Path, tmp_path: Path) -> None:
    out = pack_dataset(root, tmp_path / "train.h5")
    assert out == tmp_path / "train.h5" and not (tmp_path / ".train.h5.tmp").exists()
    packed = read_packed(out)
    dataset = open_dataset(root)
    assert json.loads(packed["attrs"]["dataset_json"]) == dataset.meta
    for trial in dataset.trials():
        group = packed["trials"][trial.name]
        assert json.loads(group["attrs"]["trial_json"]) == trial.meta
        references = sorted(k for k in group if k.startswith("reference_"))
        assert references == [Path(n).stem for n in trial.meta["reference_images"]]
        for name in references:
            assert np.array_equal(group[name], trial.load_reference(int(name[-1])))
        for sub in trial.sub_trials():
            key = f"sub_{sub.index}"
            if sub.status != "complete":
                assert key not in group  # interrupted sub-trials stay out unless asked for
                continue
            data = group[key]
            assert json.loads(data["attrs"]["frames_json"]) == sub.meta
            assert data["images_1"].shape == (5, 48, 64, 3) and data["images_1"].dtype == np.uint8
            for frame in (0, 4):
                one, two = sub.load_images(frame)
                assert np.array_equal(data["images_1"][frame], one) and np.array_equal(data["images_2"][frame], two)
            assert np.array_equal(data["measured_opening_mm"], [r.measured_opening_mm for r in sub.frames])
            assert np.array_equal(data["sensor_timestamps_s"], [r.sensor_timestamps_s for r in sub.frames])
            assert np.array_equal(data["slip"], [r.slip for r in sub.frames]) and data["slip"].dtype == bool
            assert data["object"][0].tolist() == ["contact_closing", "contact_closing"]
            assert data["labels_mm"].tolist() == list(sub.labels_mm)
            assert np.array_equal(data["target_mm"], sub.targets_mm) and data["target_mm"].shape == (5, 2)
            assert data["phase"].tolist() == ["open"] * 5 and data["mm_per_count"].tolist() == [85 / 227] * 2
    index = packed["index"]
    assert len(index["frame"]) == (4 + 4 + 1) * 5  # complete sub-trials only
    assert index["trial"].tolist()[:5] == [1] * 5 and index["frame"].tolist()[:5] == [0, 1, 2, 3, 4]
    assert set(index["material"].tolist()) == {"wood", "foam"}
    assert not index["interrupted"].any()
    row = 7  # trial 1 (first active agent 1), sub-trial 2, frame 2
    assert (index["trial"][row], index["sub_trial"][row], index["frame"][row]) == (1, 2, 2)
    assert index["group"][row] == "trials/trial_001/sub_2" and index["active_agent"][row] == 2
    assert index["labels_mm"][row].tolist() == [19.5, 19.5]  # both agents: the sub-trial's slippage opening
    assert index["target_mm"].shape == (45, 2)
    assert index["target_mm"][row].tolist() == [19.5 - 2 * 85 / 227] * 2  # S less the default margin
    assert (packed["attrs"]["version"], packed["attrs"]["agents"], packed["attrs"]["dataset_version"]) == (3, 2, 3)


def test_a_training_script_reads_pairs_through_the_index(root: Path, tmp_path: Path) -> None:
    out = pack_dataset(root, tmp_path / "train.h5")
    with h5py.File(out, "r") as h5:
        group = h5["index/group"].asstr()[10]
        frame = int(h5["index/frame"][10])
        image = h5[group]["images_2"][frame]
        label = h5["index/labels_mm"][10]
        chunks = h5[group]["images_1"].chunks
        compression = h5[group]["images_1"].compression
    sub = open_dataset(root).trial(int(group.split("/")[1][6:])).sub_trials()[int(group[-1]) - 1]
    assert np.array_equal(image, sub.load_images(frame)[1])
    assert label.tolist() == list(sub.labels_mm)
    assert chunks == (1, 48, 64, 3) and compression == "gzip"


def test_include_interrupted_marks_their_rows(root: Path, tmp_path: Path) -> None:
    packed = read_packed(pack_dataset(root, tmp_path / "all.h5", include_interrupted=True))
    interrupted = packed["trials"]["trial_003"]["sub_2"]
    assert interrupted["attrs"]["status"] == "interrupted" and interrupted["images_1"].shape[0] == 3
    assert np.isnan(interrupted["target_mm"]).all() and np.isnan(interrupted["labels_mm"]).all()
    index = packed["index"]
    assert len(index["frame"]) == 45 + 3 and index["interrupted"].sum() == 3
    assert index["group"][index["interrupted"]].tolist() == ["trials/trial_003/sub_2"] * 3
    assert np.isnan(index["target_mm"][index["interrupted"]]).all()
    assert not np.isnan(index["target_mm"][~index["interrupted"]]).any()


def test_empty_trials_pack_displacement_targets_and_no_label(tmp_path: Path) -> None:
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    write_trial(writer, "empty", seed=1)
    index = read_packed(pack_dataset(tmp_path / "ds", tmp_path / "e.h5"))["index"]
    sub = open_dataset(tmp_path / "ds").trial(1).sub_trials()[0]
    openings = np.array([r.measured_opening_mm for r in sub.frames])
    np.testing.assert_allclose(index["target_mm"][:5], openings - 1.5)
    assert np.isnan(index["labels_mm"]).all()


def test_a_format_1_folder_packs_relabelled(root: Path, tmp_path: Path) -> None:
    downgrade_to_v1(root)
    packed = read_packed(pack_dataset(root, tmp_path / "v1.h5"))
    assert (packed["attrs"]["version"], packed["attrs"]["dataset_version"]) == (3, 1)
    index = packed["index"]
    row = 7  # trial 1, sub-trial 2 (agent 2 active): format 1 stored agent 1's own 18.70 mm
    assert json.loads(packed["trials"]["trial_001"]["sub_2"]["attrs"]["frames_json"])["labels_mm"]["1"] == 18.7
    assert index["labels_mm"][row].tolist() == [19.5, 19.5]
    assert index["target_mm"][row].tolist() == [19.5 - 2 * 85 / 227] * 2


def test_pack_refuses_a_dataset_with_problems(root: Path, tmp_path: Path) -> None:
    next((root / "trial_001").glob("sub_1_*/1_*_f03.png")).unlink()
    with pytest.raises(DataError, match=r"1 validation problem\(s\), first: trial_001/sub_1_slip_19\.50mm/1_w"):
        pack_dataset(root, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / ".x.h5.tmp").exists()


def test_pack_refuses_bad_destinations(root: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="write the pack outside the dataset folder"):
        pack_dataset(root, root / "inside.h5")
    with pytest.raises(DataError, match="does not exist"):
        pack_dataset(root, tmp_path / "no" / "x.h5")
    with pytest.raises(DataError, match="no such dataset folder"):
        pack_dataset(tmp_path / "none", tmp_path / "x.h5")


def test_read_packed_refuses_other_files(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5.attrs["format"] = "robomimic"
    with pytest.raises(DataError, match="not a gripkit pack"):
        read_packed(tmp_path / "other.h5")
    (tmp_path / "text.h5").write_text("no")
    with pytest.raises(DataError, match="cannot read as HDF5"):
        read_packed(tmp_path / "text.h5")


def test_a_pack_reads_as_the_dataset_it_was_made_of(root: Path, tmp_path: Path) -> None:
    """`open_dataset` on a pack gives the folder's trials, sub-trials, frames, targets, images and references, so
    `dataset info`, `replay` and `dataset view` take a pack; validate, pack and export refuse one in one line."""
    from gripkit.cli import main
    from gripkit.errors import UsageError

    pack = pack_dataset(root, tmp_path / "ds.h5")
    folder, packed = open_dataset(root), open_dataset(pack)
    assert packed.version == folder.version and packed.agents == 2 and packed.trial_names() == folder.trial_names()
    for there, here in zip(folder.trials(), packed.trials(), strict=True):
        assert (here.name, here.material, here.status) == (there.name, there.material, there.status)
        if there.meta["reference_images"]:
            assert np.array_equal(here.load_reference(1), there.load_reference(1))
        complete = [s for s in there.sub_trials() if s.status == "complete"]
        assert [s.folder for s in here.sub_trials()] == [s.folder for s in complete]
        for a, b in zip(complete, here.sub_trials(), strict=True):
            assert b.frames == a.frames and np.array_equal(b.targets_mm, a.targets_mm)
            assert all(np.array_equal(x, y) for x, y in zip(b.load_images(3), a.load_images(3), strict=True))
    info = packed.info()
    assert info["materials"]["wood"]["complete"] == 1 and info["bytes"] == pack.stat().st_size
    assert packed.trial("2").name == "trial_002"
    with pytest.raises(UsageError, match=r"ds\.h5: a pack, not a dataset folder"):
        pack_dataset(pack, tmp_path / "again.h5")
    with pytest.raises(SystemExit) as stopped:
        main(["dataset", "validate", str(pack)])
    assert stopped.value.code == 2
