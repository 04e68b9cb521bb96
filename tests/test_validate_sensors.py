"""`dataset validate` reads what the sensors saw: a dead, blinded, stalled or moved sensor in a recorded dataset is a
problem of its own (and `pack` refuses the dataset), and a slip sub-trial recorded with nothing held is a problem
whatever the material's preset says (collect warns at the end of such a trial).

The datasets are real simulated collections; the faults are written into them as a failing camera would have
delivered them, through the dataset's own PNG encoder.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.dataset import encode_png, load_png
from gripkit.dataset.protocol import load_materials
from gripkit.dataset.validate import check_dataset
from gripkit.sim.rig import build_sim_rig
from tests.test_collect_sim import assert_one_line_error, collect_in_process, gripkit


@pytest.fixture
def dataset(wood_trial_copy: Path) -> Path:
    return wood_trial_copy


def sub_trial(root: Path, index: int = 2) -> Path:
    return next((root / "trial_001").glob(f"sub_{index}_slip_*"))


def agent_frames(folder: Path, agent: int) -> list[Path]:
    frames = json.loads((folder / "frames.json").read_text())["frames"]
    return [folder / frame["files"][agent - 1] for frame in frames]


def rewrite(paths: list[Path], change) -> None:
    """Each image replaced by `change(image, position)` (RGB), encoded as the writer encodes."""
    images = [load_png(p) for p in paths]
    for position, path in enumerate(paths):
        path.write_bytes(encode_png(change(images, position)))


FAULTS = {
    "dark": (lambda images, i: np.zeros_like(images[i]), "dark frame (mean brightness 0 of 255)"),
    "saturated": (lambda images, i: np.full_like(images[i], 255), "saturated or blank frame"),
    "frozen": (lambda images, i: images[0], "frozen frame (identical to the one before)"),
    "shifted": (lambda images, i: np.roll(images[i], 16, axis=1), "the whole view moved by (+16,"),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_failed_sensor_in_one_sub_trial_is_its_own_problem_and_pack_refuses(dataset: Path, fault: str) -> None:
    change, words = FAULTS[fault]
    folder = sub_trial(dataset)
    paths = agent_frames(folder, 2)
    rewrite(paths, change)
    result = gripkit("dataset", "validate", str(dataset))
    assert result.returncode == 1, result.stdout
    flagged = [line for line in result.stdout.splitlines() if "sensor:" in line]
    count = len(paths) - 1 if fault == "frozen" else len(paths)  # the first frame of a frozen run is live
    assert flagged == [line for line in flagged if line.startswith(f"{folder}: agent 2 sensor: {count} of "
                                                                   f"{len(paths)} frames {fault}")], flagged
    assert len(flagged) == 1 and words in flagged[0], flagged
    packed = gripkit("dataset", "pack", str(dataset), "--out", str(dataset.parent / "ds.h5"))
    assert_one_line_error(packed, "validation problem(s)", "agent 2 sensor")
    assert packed.returncode == 5 and not (dataset.parent / "ds.h5").exists()


def test_a_dark_reference_is_a_problem_of_the_reference(dataset: Path) -> None:
    reference = dataset / "trial_001" / "reference_1.png"
    reference.write_bytes(encode_png(np.zeros_like(load_png(reference))))
    problems = [str(p) for p in check_dataset(dataset).problems]
    assert problems == ["trial_001/reference_1.png: the no-contact reference is a dark frame (mean brightness 0 "
                        "of 255): is the sensor lit and connected?"]


def test_a_frame_delivered_twice_is_not_a_stalled_camera(dataset: Path) -> None:
    paths = agent_frames(sub_trial(dataset), 1)
    rewrite(paths[5:7], lambda images, i: images[0])  # frame 6 is frame 5 again (a duplicate), nothing else
    assert check_dataset(dataset).problems == []
    rewrite(paths[5:8], lambda images, i: images[0])  # three in a row: a stalled camera
    assert [p.what.split(" (")[0] for p in check_dataset(dataset).problems] == ["agent 1 sensor: 2 of "
                                                                                 f"{len(paths)} frames frozen"]


def test_a_slip_trial_recorded_with_nothing_held_is_a_problem_whatever_the_preset(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A foam preset that turns the grasp check off (the shipped one did: `collect --sim -m foam --object empty`
    recorded complete 4/4): on a rig with no slip probe (a real one) a grasp on nothing records complete 4/4.
    Collect warns at the end of the trial and validate reports each sub-trial (exit 1)."""
    presets = tmp_path / "m.toml"
    foam = load_materials()["foam"]
    presets.write_text(f'[foam]\ndescription = "foam"\ninitial_width_mm = {foam.initial_width_mm}\n'
                       f'slip_opening_mm = {foam.slip_opening_mm}\nsim_object = "foam_block"\ngrasp_check = false\n')
    out = tmp_path / "ds"
    rig = build_sim_rig("empty", seed=1)
    try:
        with caplog.at_level(logging.WARNING, logger="gripkit"):
            run_collection(rig, CollectionRequest(material="foam", out=out, trials=1, seed=1, materials_path=presets))
    finally:
        rig.close()
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "complete" and [s["status"] for s in trial["sub_trials"]] == ["complete"] * 4
    warned = [r.getMessage() for r in caplog.records if "no sensor shows contact in any of its" in r.getMessage()]
    assert len(warned) == 4 and all(m.startswith("trial_001/sub_") and "foam preset's grasp check is off" in m
                                    and m.endswith("the dataset's validation reports it as a problem")
                                    for m in warned), warned
    result = gripkit("dataset", "validate", str(out))
    assert result.returncode == 1
    flagged = [line for line in result.stdout.splitlines() if "no sensor shows contact in any of its" in line]
    assert len(flagged) == 4 and all("was anything held?" in line for line in flagged), result.stdout


def test_a_foam_trial_that_held_the_block_warns_of_nothing(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="gripkit"):
        collect_in_process(tmp_path / "ds", "foam", trials=1)
    assert not [r for r in caplog.records if "shows contact" in r.getMessage()]
    assert check_dataset(tmp_path / "ds").problems == []
