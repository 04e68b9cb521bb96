"""`gripkit replay` end to end in a subprocess, on a trial collected on the simulated rig in this module.

Every bad input ends with exit code != 0 and ONE line on stderr, never a traceback.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.sim.rig import build_sim_rig
from tests.dataset_builder import small_protocol

PAIRS = 5
"""The protocol's planned opening steps; a sub-trial records more (light contact, steps until slip, past slip)."""


def gripkit(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=120
    )


def assert_one_line_error(result: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert result.returncode != 0, result.stdout
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gripkit: error: "), result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("cli_replay")
    protocol = small_protocol(folder, pairs=PAIRS)
    rig = build_sim_rig("wood_block", seed=2)
    try:
        run_collection(
            rig, CollectionRequest(material="wood", out=folder / "ds", seed=5, protocol_path=Path(protocol.source))
        )
    finally:
        rig.close()
    return folder / "ds"


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli_weights") / "two.npz"
    result = gripkit("weights", "init", "--kind", "two-agent", "--out", path)
    assert result.returncode == 0, result.stderr
    return path


def frames_json(dataset: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((dataset / "trial_001").glob("sub_*/frames.json"))]


def recorded_count(dataset: Path) -> int:
    """How many pairs trial_001 recorded, over all its sub-trials, as frames.json lists them."""
    return sum(len(raw["frames"]) for raw in frames_json(dataset))


def test_summary_table(dataset: Path) -> None:
    result = gripkit("replay", "trial_001", "--dataset", dataset)
    assert result.returncode == 0, result.stderr
    rows = [line.strip("│ ").split("│") for line in result.stdout.splitlines() if line.startswith("│")]
    assert len(rows) == 4
    for row, raw in zip(rows, frames_json(dataset), strict=True):
        cells = [c.strip() for c in row]
        labels = f"{raw['labels_mm']['1']:.2f} / {raw['labels_mm']['2']:.2f}"
        assert cells[:5] == [str(raw["sub_trial"]), str(raw["active_agent"]), "complete", str(len(raw["frames"])),
                             labels]
    assert "trial_001  wood  (complete)" in result.stdout


def test_json_with_weights(dataset: Path, weights: Path) -> None:
    result = gripkit("replay", "1", "--dataset", dataset, "--weights", weights, "--json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["trial"] == "trial_001" and document["on_rig"] is None
    written = frames_json(dataset)
    assert [s["pairs"] for s in document["sub_trials"]] == [len(raw["frames"]) for raw in written]
    for summary, raw in zip(document["sub_trials"], written, strict=True):
        assert summary["label_mm"] == [raw["labels_mm"]["1"], raw["labels_mm"]["2"]]
    predictions = document["predictions"]
    recorded = [f for raw in written for f in raw["frames"]]
    assert predictions["kind"] == "two-agent" and len(predictions["frames"]) == len(recorded)
    for frame, raw_frame in zip(predictions["frames"], recorded, strict=True):
        assert frame["label_mm"] == pytest.approx(raw_frame["target_mm"]), "each frame's stored target"
        assert frame["error_mm"] == pytest.approx([t - lab for t, lab in zip(frame["target_mm"], frame["label_mm"],
                                                                            strict=True)])


def test_plot_writes_a_png_that_decodes(dataset: Path, weights: Path, tmp_path: Path) -> None:
    plain, predicted = tmp_path / "plain.png", tmp_path / "predicted.png"
    assert gripkit("replay", "1", "--dataset", dataset, "--plot", plain).returncode == 0
    result = gripkit("replay", "1", "--dataset", dataset, "--weights", weights, "--plot", predicted)
    assert result.returncode == 0, result.stderr
    assert f"plot written to {predicted}" in result.stdout
    # a simulated trial without --weights runs the shipped demo weights: both plots have the error panel
    plain_image, predicted_image = cv2.imread(str(plain)), cv2.imread(str(predicted))
    assert plain_image.shape[1] == 1200 and plain_image.shape[2] == 3  # 12 in at 100 dpi
    assert predicted_image.shape == plain_image.shape, "both with the error panel"


def test_on_rig_sim_replays_into_the_default_folder(dataset: Path, tmp_path: Path) -> None:
    result = gripkit("replay", "1", "--dataset", dataset, "--on-rig", "--sim", "--json", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    on_rig = json.loads(result.stdout)["on_rig"]
    assert on_rig["frames"] == recorded_count(dataset) == len(on_rig["per_frame"])
    assert on_rig["simulated"] is True and on_rig["clamped_commands"] == 0
    out = tmp_path / "replay" / "trial_001"
    for frame in on_rig["per_frame"]:
        assert all((out / name).is_file() for name in frame["files"])
    assert all(np.isfinite(frame["pixel_difference"]).all() for frame in on_rig["per_frame"])


def test_a_second_replay_into_the_same_folder_needs_force(dataset: Path, tmp_path: Path) -> None:
    """The folder's earlier replay is refused unless --force; the command's --force did not reach it, so an earlier
    replay could not be overwritten at all."""
    on_rig = ("replay", "1", "--dataset", dataset, "--on-rig", "--sim", "--out", tmp_path / "out", "--json")
    assert gripkit(*on_rig).returncode == 0
    again = gripkit(*on_rig)
    assert_one_line_error(again, "already holds a replay")
    forced = gripkit(*on_rig, "--force")
    assert forced.returncode == 0, forced.stderr
    assert json.loads(forced.stdout)["on_rig"]["frames"] == recorded_count(dataset)


def write_weights(source: Path, target: Path, change: Callable[[dict[str, np.ndarray]], None]) -> Path:
    with np.load(source, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    change(arrays)
    np.savez(target, **arrays)
    return target


def _set(name: str, value: np.ndarray) -> Callable[[dict[str, np.ndarray]], None]:
    return lambda arrays: arrays.__setitem__(name, value)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (_set("kind", np.array("three-agent")), "array 'kind' is 'three-agent'"),
        (_set("A_f", np.zeros(7)), "array 'L_q' has shape (20, 20), expected (7, 7)"),
        (_set("alpha", np.array(np.nan)), "array 'alpha' is nan"),
    ],
    ids=["wrong-kind", "wrong-shape", "nan"],
)
def test_bad_weights_are_one_line(dataset: Path, weights: Path, tmp_path: Path, change, needle: str) -> None:
    bad = write_weights(weights, tmp_path / "bad.npz", change)
    assert_one_line_error(gripkit("replay", "1", "--dataset", dataset, "--weights", bad), str(bad), needle)


def test_bad_inputs_are_one_line(dataset: Path, tmp_path: Path) -> None:
    cases = [
        (("replay", "trial_009", "--dataset", dataset), ("no trial 'trial_009'", "near: trial_001")),
        (("replay", "1", "--dataset", tmp_path / "missing"), ("no such dataset folder",)),
        (("replay", "1", "--dataset", tmp_path), ("not a gripkit dataset",)),
        (("replay", "1", "--dataset", dataset, "--weights", tmp_path / "none.npz"), ("does not exist",)),
        (("replay", "1", "--dataset", dataset, "--on-rig"), ("no rig to run on", "--sim")),
        (("replay", "1", "--dataset", dataset, "--on-rig", "--rig", tmp_path / "rig.toml"), ("rig.toml",)),
        (("replay", "1", "--dataset", dataset, "--sim"), ("--sim only applies", "--on-rig")),
        (("replay", "1", "--dataset", dataset, "--plot", tmp_path / "p.jpg"), ("must end in .png",)),
        (("replay", "1", "--dataset", dataset, "--plot", tmp_path / "no" / "p.png"), ("does not exist",)),
        (("replay", "1", "--dataset", dataset, "--on-rig", "--sim", "--object", "banana_xl"), ("banana_xl",)),
        (("replay", "1", "--dataset", dataset, "--on-rig", "--sim", "--out", dataset / "x"), ("inside the dataset",)),
    ]
    for args, needles in cases:
        assert_one_line_error(gripkit(*args, cwd=tmp_path), *needles)
    assert not (dataset / "x").exists()


def test_unwritable_plot_or_out_is_refused_before_the_rig_moves(dataset: Path, tmp_path: Path) -> None:
    """Found only after a replay on the rig, these would cost the whole run: refused first, in one line."""
    (tmp_path / "folder.png").mkdir()
    (tmp_path / "file").write_text("")
    on_rig = ("replay", "1", "--dataset", dataset, "--on-rig", "--sim")
    cases = [
        ((*on_rig, "--plot", tmp_path / "folder.png"), ("--plot", "folder.png is a folder")),
        ((*on_rig, "--plot", "/proc/gripkit_plot.png"), ("--plot /proc/gripkit_plot.png cannot be written",)),
        ((*on_rig, "--out", tmp_path / "file" / "out"), ("replay output", "cannot be created")),
    ]
    for args, needles in cases:
        assert_one_line_error(gripkit(*args, cwd=tmp_path), *needles)
    assert not (tmp_path / "replay").exists(), "refused before anything was replayed"


def test_broken_frames_json_is_one_line(dataset: Path, tmp_path: Path) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    frames = next((copy / "trial_001").glob("sub_2_*")) / "frames.json"
    frames.write_text(frames.read_text()[:200])
    assert_one_line_error(gripkit("replay", "1", "--dataset", copy), str(frames), "broken JSON")


def test_json_stays_json_when_a_frame_lacks_its_opening(dataset: Path, tmp_path: Path) -> None:
    """A frame without a measured opening (null) is skipped in the ranges: no NaN, which is not JSON."""
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    path = next((copy / "trial_001").glob("sub_1_*")) / "frames.json"
    meta = json.loads(path.read_text())
    meta["frames"][1]["measured_opening_mm"] = [None, meta["frames"][1]["measured_opening_mm"][1]]
    path.write_text(json.dumps(meta))
    result = gripkit("replay", "1", "--dataset", copy, "--json")
    assert result.returncode == 0, result.stderr

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in the JSON output")

    first = json.loads(result.stdout, parse_constant=refuse)["sub_trials"][0]
    measured = [f["measured_opening_mm"][0] for f in meta["frames"] if f["measured_opening_mm"][0] is not None]
    assert first["opening_range_mm"][0] == [min(measured), max(measured)]
    table = gripkit("replay", "1", "--dataset", copy)
    assert table.returncode == 0 and "nan" not in table.stdout


def test_sim_replay_of_a_real_recording_needs_an_object(dataset: Path, tmp_path: Path) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    meta_path = copy / "trial_001" / "trial.json"
    meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), "sim_object": None}))
    result = gripkit("replay", "1", "--dataset", copy, "--on-rig", "--sim", cwd=tmp_path)
    assert_one_line_error(result, "trial_001 was not recorded on the simulated rig", "--object")
