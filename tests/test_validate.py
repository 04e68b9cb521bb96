"""The validator finds and names each kind of corruption in a real dataset, and passes interrupted data."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.dataset import DatasetWriter
from gripkit.dataset.validate import check_dataset, validate_dataset
from gripkit.errors import DataError
from tests.dataset_builder import RIG, begin, downgrade_to_v1, small_protocol, write_sub_trial, write_trial

SUB = "trial_002/sub_1_slip_23.50mm"  # trial_002 is foam, first active agent 2
PNG = f"{SUB}/2_w22.23mm_f01.png"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("pristine")
    writer = DatasetWriter.create(folder / "ds", rig=RIG, protocol=small_protocol(folder, pairs=5))
    for seed, material in enumerate(("wood", "foam", "empty"), start=1):
        write_trial(writer, material, seed=seed)
    return folder / "ds"


@pytest.fixture
def root(pristine: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "ds"
    shutil.copytree(pristine, copy)
    return copy


def problems(root: Path) -> list[str]:
    return [str(p) for p in validate_dataset(root)]


def edit_json(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_a_consistent_dataset_has_no_problems_and_counts_everything(root: Path) -> None:
    report = check_dataset(root)
    assert report.problems == [] and report.notes == []
    assert (report.trials, report.sub_trials, report.pairs, report.images) == (3, 12, 60, 126)
    assert (root / PNG).is_file()


def test_deleted_png(root: Path) -> None:
    (root / PNG).unlink()
    assert problems(root) == [f"{PNG}: missing (frame 1 of frames.json)"]


def test_truncated_png(root: Path) -> None:
    data = (root / PNG).read_bytes()
    (root / PNG).write_bytes(data[: len(data) // 2])
    assert problems(root) == [f"{PNG}: truncated PNG (no end chunk)"]


def test_corrupt_png_body(root: Path) -> None:
    data = bytearray((root / PNG).read_bytes())
    data[60:200] = bytes(140)  # inside the image data; the file still ends with its IEND chunk
    (root / PNG).write_bytes(bytes(data))
    assert problems(root) == [f"{PNG}: damaged PNG (chunk 'IDAT' fails its CRC)"]


def test_not_a_png(root: Path) -> None:
    (root / PNG).write_text("hello")
    assert problems(root) == [f"{PNG}: not a PNG file"]


def test_image_of_another_size(root: Path) -> None:
    ok, data = cv2.imencode(".png", np.zeros((24, 64, 3), np.uint8))
    (root / PNG).write_bytes(data.tobytes())
    assert problems(root) == [f"{PNG}: image is 64x24, the dataset's images are 64x48"]


def test_wrong_label(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d["labels_mm"].update({"2": 23.9}))
    assert problems(root) == [
        f"{SUB}/frames.json: labels_mm[1] is 23.50 mm, expected 23.90 mm: every agent's label is the sub-trial's "
        "slippage opening (the active agent's)",
        f"{SUB}/frames.json: labels_mm 23.90 mm is not the slippage opening: the active gripper's widest opening "
        "step is 23.50 mm",
        f"{SUB}/frames.json: frame 0: target_mm is [{23.5 - 2 * 85 / 227}, {23.5 - 2 * 85 / 227}], the rule gives "
        "[23.1511, 23.1511]; 5 frames differ",
        f"{SUB}: folder name does not match the active agent's label 23.90 mm (expected sub_1_slip_23.90mm)",
    ]


def test_stationary_label_of_its_own_opening_is_the_old_rule(root: Path) -> None:
    """Format 2 gives both agents S: a stationary gripper labelled with its own held opening is a problem."""
    edit_json(root / SUB / "frames.json", lambda d: d["labels_mm"].update({"1": 21.8}))
    assert problems(root) == [
        f"{SUB}/frames.json: labels_mm[1] is 21.80 mm, expected 23.50 mm: every agent's label is the sub-trial's "
        "slippage opening (the active agent's)"
    ]


def test_stored_targets_must_follow_the_rule(root: Path) -> None:
    def edit(d: dict) -> None:
        d["frames"][2]["target_mm"] = [21.8, 23.5]
        del d["frames"][3]["target_mm"]

    edit_json(root / SUB / "frames.json", edit)
    assert problems(root) == [
        f"{SUB}/frames.json: frame 2: target_mm is [21.8, 23.5], the rule gives [22.7511, 22.7511]; 2 frames differ"
    ]
    edit_json(root / SUB / "frames.json", lambda d: d.update(target_rule="empty_displacement"))
    assert any(p.startswith(f"{SUB}/frames.json: target_rule 'empty_displacement' with target_margin_counts 2.0 is "
                            "not a rule") for p in problems(root))


def test_format_3_rule_fields_and_phases(root: Path) -> None:
    """The margin, the counts and how S was observed are checked; frames past slip lie past S, in order."""
    edit_json(root / SUB / "frames.json", lambda d: d.update(target_margin_counts=11, mm_per_count=[0.37]))
    found = problems(root)
    assert any("target_margin_counts 11 is not a rule (target margin must be 0 to 10" in p for p in found)
    assert f"{SUB}/frames.json: mm_per_count must list each agent's gripper count in mm (or null), got [0.37]" in found
    edit_json(root / SUB / "frames.json", lambda d: d.update(target_margin_counts=2.0, mm_per_count=[0.374, 0.374],
                                                             slip_opening_source="guess"))
    assert any("slip_opening_source must be one of world, routine, got 'guess'" in p for p in problems(root))

    def past_slip_too_early(d: dict) -> None:
        d.update(slip_opening_source="routine", mm_per_count=[85 / 227, 85 / 227])
        d["frames"][1]["phase"] = "past_slip"
        d["frames"][1]["slip"][d["active_agent"] - 1] = True

    edit_json(root / SUB / "frames.json", past_slip_too_early)
    assert f"{SUB}/frames.json: phases are out of the routine's order (grasp, open, past_slip)" in problems(root)


def test_empty_targets_are_displacements_of_each_frame(root: Path) -> None:
    sub = next((root / "trial_003").glob("sub_2_*"))
    frames = json.loads((sub / "frames.json").read_text())
    assert frames["labels_mm"] is None and frames["target_rule"] == "empty_displacement"
    assert frames["empty_target_displacement_mm"] == -1.5
    for frame in frames["frames"]:
        assert frame["target_mm"] == pytest.approx([o - 1.5 for o in frame["measured_opening_mm"]])

    def shift(d: dict) -> None:
        d["frames"][1]["target_mm"] = [28.5, 28.5]  # a fixed absolute target, as LeTac-MPC's code had it
        d["empty_target_displacement_mm"] = -2.0

    edit_json(sub / "frames.json", shift)
    found = problems(root)
    rel = f"trial_003/{sub.name}/frames.json"
    assert found[0] == f"{rel}: empty_target_displacement_mm is -2.0, the rule's is -1.5"
    assert found[1].startswith(f"{rel}: frame 1: target_mm is [28.5, 28.5], the rule gives [")
    assert len(found) == 2
    edit_json(sub / "frames.json", lambda d: d.update(labels_mm={"1": 30.0, "2": 30.0}))
    assert any("labels_mm must be null in an empty sub-trial" in p for p in problems(root))


def test_an_interrupted_sub_trial_has_no_label(root: Path) -> None:
    writer = DatasetWriter.resume(root, rig=RIG, protocol=small_protocol(root.parent, pairs=5))
    trial = begin(writer, seed=9)
    write_sub_trial(trial, 1, np.random.default_rng(9), pairs=2).abort("operator stopped")
    trial.finish("interrupted", "operator stopped")
    frames = root / "trial_004" / "sub_1_interrupted" / "frames.json"
    assert json.loads(frames.read_text())["labels_mm"] is None and problems(root) == []
    edit_json(frames, lambda d: d.update(labels_mm={"1": 18.7, "2": 19.0}))
    assert problems(root) == [
        "trial_004/sub_1_interrupted/frames.json: labels_mm must be null in an interrupted sub-trial, got "
        "{'1': 18.7, '2': 19.0}"
    ]


def test_a_format_1_dataset_validates_by_its_own_rule(root: Path) -> None:
    downgrade_to_v1(root)
    assert check_dataset(root).problems == []
    # Format 1's own contract still holds: each gripper's label lies at its own last opening.
    edit_json(root / SUB / "frames.json", lambda d: d["labels_mm"].update({"1": 23.5}))
    assert problems(root) == [
        f"{SUB}/frames.json: labels_mm[1] 23.50 mm is 1.70 mm from the gripper's last measured opening 21.80 mm "
        "(allowed 0.05 mm)"
    ]


def test_wrong_slip_flag(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d["frames"][2]["slip"].__setitem__(0, True))
    assert problems(root) == [
        f"{SUB}/frames.json: frame 2: slip[1] is True, expected False (phase open, active agent 2)"
    ]


def test_slip_never_labelled_in_an_empty_trial(root: Path) -> None:
    sub = next((root / "trial_003").glob("sub_1_*"))
    edit_json(sub / "frames.json", lambda d: d["frames"][0]["slip"].__setitem__(0, True))
    assert problems(root) == [
        f"trial_003/{sub.name}/frames.json: frame 0: slip[1] is True, expected False (phase close, active agent 1)"
    ]


def test_renamed_sub_trial_folder(root: Path) -> None:
    (root / SUB).rename(root / "trial_002/sub_1_slip_24.00mm")
    found = problems(root)
    assert "trial_002/sub_1_slip_24.00mm: folder name does not match the active agent's label 23.50 mm " \
        "(expected sub_1_slip_23.50mm)" in found
    assert "trial_002/trial.json: lists sub-trial folder sub_1_slip_23.50mm but it is missing" in found
    assert "trial_002/sub_1_slip_24.00mm: not listed in trial.json sub_trials" in found


def test_renamed_trial_folder(root: Path) -> None:
    (root / "trial_002").rename(root / "trial_009")
    found = problems(root)
    assert "trial_009/trial.json: trial 2 / name 'trial_002' do not match the folder trial_009" in found
    assert "dataset.json: the trial index lists trial_002 but there is no folder trial_002/" in found


def test_a_folder_named_complete_that_is_not(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d.update(status="interrupted"))
    assert f"{SUB}/frames.json: status is 'interrupted' in a folder named as complete" in problems(root)


@pytest.mark.parametrize("name", ["dataset.json", "trial_002/trial.json", f"{SUB}/frames.json"])
def test_broken_json(root: Path, name: str) -> None:
    (root / name).write_text('{"format": ')
    found = problems(root)
    assert found[0].startswith(f"{name}: broken JSON (Expecting value at line 1 column 12)")


@pytest.mark.parametrize(
    ("name", "key", "value", "expected"),
    [
        (f"{SUB}/frames.json", "active_agent", True, "active_agent must be 1 or 2, got True"),
        ("trial_002/trial.json", "sub_trials", -1, "sub_trials must be a list"),
        ("trial_002/trial.json", "reference_images", [[]], "trial_002/[]: listed in trial.json but missing"),
        ("trial_001/trial.json", "first_active_agent", "x", "first_active_agent must be 1 or 2, got 'x'"),
    ],
)
def test_hand_edited_values_of_the_wrong_type_are_problems_not_crashes(
    root: Path, name: str, key: str, value: object, expected: str
) -> None:
    edit_json(root / name, lambda d: d.update({key: value}))
    assert any(expected in p for p in problems(root)), problems(root)


@pytest.mark.parametrize(
    ("key", "value"), [("sub_trial", "x"), ("labels_mm", {}), ("labels_mm", {"1": None, "2": 3.0})]
)
def test_the_reader_names_a_malformed_sub_trial(root: Path, key: str, value: object) -> None:
    from gripkit.dataset import open_dataset

    edit_json(root / SUB / "frames.json", lambda d: d.update({key: value}))
    with pytest.raises(DataError, match=f"{SUB}/frames.json: malformed sub_trial or labels_mm"):
        open_dataset(root).trial(2).sub_trials()


def test_info_of_a_dataset_whose_rig_or_protocol_was_edited_away(root: Path) -> None:
    from gripkit.dataset import open_dataset

    edit_json(root / "dataset.json", lambda d: d.update(rig="x", protocol=[1]))
    info = open_dataset(root).info()
    assert info["agents"] == [] and info["protocol"]["name"] is None
    assert any("rig must describe two agents" in p for p in problems(root))


def test_json_of_another_version_or_format(root: Path) -> None:
    edit_json(root / "dataset.json", lambda d: d.update(version=4))
    assert problems(root) == ["dataset.json: version is 4, this gripkit reads versions 1, 2 and 3"]
    edit_json(root / "dataset.json", lambda d: d.update(version=3, format="lerobot"))
    assert problems(root) == ["dataset.json: format is 'lerobot', expected 'gripkit-slippage'"]


def test_edited_protocol_is_caught_by_its_hash(root: Path) -> None:
    edit_json(root / "dataset.json", lambda d: d["protocol"]["jitter"].update(initial_width_mm=2.0))
    assert problems(root) == [
        "dataset.json: protocol_sha256 does not match the recorded protocol (edited by hand?)"
    ]
    edit_json(root / "dataset.json", lambda d: d["protocol"]["motion"].update(force_pct="high"))
    assert problems(root) == [
        "dataset.json: unusable protocol: protocol: motion.force_pct must be a number > 0 and <= 100 %, got 'high'"
    ]


def test_file_name_width_that_is_not_the_measured_opening(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d["frames"][1]["measured_opening_mm"].__setitem__(1, 22.3))
    found = problems(root)
    assert found == [
        f"{SUB}/frames.json: frame 1: files ['1_w21.80mm_f01.png', '2_w22.23mm_f01.png'] do not match its sensors, "
        "measured openings and index (expected ['1_w21.80mm_f01.png', '2_w22.30mm_f01.png'])",
        f"{SUB}/2_w22.30mm_f01.png: missing (frame 1 of frames.json)",
        f"{SUB}/2_w22.23mm_f01.png: not referenced by frames.json",
    ]


def test_frame_count_and_indices(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d["frames"].pop(2))
    found = problems(root)
    assert f"{SUB}/frames.json: frame 2 has index 3: indices run 0..count-1" in found
    assert f"{SUB}/1_w21.80mm_f02.png: not referenced by frames.json" in found
    edit_json(root / SUB / "frames.json", lambda d: d.update(frames=d["frames"][-1:]))
    assert (f"{SUB}/frames.json: a complete sub-trial has at least 2 opening steps and at most 200 frames, found 1 "
            "in 1") in problems(root)


def test_jitter_outside_the_protocol_range(root: Path) -> None:
    edit_json(root / "trial_001/trial.json", lambda d: d.update(initial_width_mm=19.2))
    assert problems(root) == [
        "trial_001/trial.json: initial_width_mm 19.2 is 0.800 mm from nominal 18.4, outside the protocol's "
        "jitter ±0.7 mm"
    ]


def test_roles_must_swap_within_a_trial(root: Path) -> None:
    edit_json(root / SUB / "frames.json", lambda d: d.update(active_agent=1, stationary_agent=2))
    found = problems(root)
    assert f"{SUB}/frames.json: active_agent is 1, expected 2: roles swap every sub-trial starting from the " \
        "trial's first_active_agent 2" in found


def test_first_active_agent_must_alternate_between_complete_trials(root: Path) -> None:
    edit_json(root / "trial_002/trial.json", lambda d: d.update(first_active_agent=1))
    found = problems(root)
    assert "trial_002/trial.json: first_active_agent is 1, expected 2: the first active agent must alternate " \
        "from the previous complete trial trial_001" in found


def test_index_that_disagrees_with_the_trial(root: Path) -> None:
    edit_json(root / "dataset.json", lambda d: d["trials"][0].update(status="interrupted"))
    assert problems(root) == [
        "dataset.json: index entry trial_001: status is 'interrupted', trial.json says 'complete'"
    ]


def test_unexpected_files(root: Path) -> None:
    (root / "notes.txt").write_text("x")
    (root / "trial_001" / "extra.png").write_bytes(b"")
    (root / SUB / "frames.jsonl").write_text("{}\n")
    assert problems(root) == [
        "notes.txt: unexpected entry: not part of the dataset layout",
        "trial_001/extra.png: unexpected entry: not part of the trial layout",
        f"{SUB}/frames.jsonl: a complete sub-trial keeps no journal",
    ]


def test_missing_reference_image(root: Path) -> None:
    (root / "trial_001" / "reference_2.png").unlink()
    assert problems(root) == ["trial_001/reference_2.png: listed in trial.json but missing"]


def test_interrupted_data_is_a_note_not_a_problem(root: Path) -> None:
    writer = DatasetWriter.resume(root, rig=RIG, protocol=small_protocol(root.parent, pairs=5))
    trial = begin(writer, seed=9)
    sub = write_sub_trial(trial, 1, np.random.default_rng(9), pairs=2)
    report = check_dataset(root)  # mid-write, as after kill -9: a trial in progress with a partial sub-trial
    assert report.problems == []
    assert {n.path for n in report.notes} >= {"trial_004", "trial_004/.sub_1.partial"}
    sub.abort("sensor 2 stopped delivering frames")
    trial.finish("interrupted", "sensor 2 stopped delivering frames")
    report = check_dataset(root)
    assert report.problems == []
    assert [str(n) for n in report.notes] == [
        "trial_004: interrupted: sensor 2 stopped delivering frames",
        "trial_004/sub_1_interrupted: interrupted sub-trial: sensor 2 stopped delivering frames",
    ]


def test_missing_folder_or_not_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such dataset folder"):
        validate_dataset(tmp_path / "none")
    with pytest.raises(DataError, match=r"not a gripkit dataset \(no dataset\.json\)"):
        validate_dataset(tmp_path)
