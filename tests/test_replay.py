"""gripkit.replay on a trial collected in this module on the simulated rig (real driver, real sensors' PNGs).

Summary values are checked against frames.json as written; predictions against the encoder and MPC run frame
by frame; the rig replay on a fresh simulated rig, including clamping to tighter limits, a fault and Ctrl-C.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.control.feedback import command_velocity_mm_s
from gripkit.dataset import open_dataset
from gripkit.dataset.labels import TargetSettings
from gripkit.drivers.base import SafeState
from gripkit.errors import ConfigError, DataError, Interrupted, SensorError, UsageError
from gripkit.figures.trial import plot_trial, trial_figure
from gripkit.guard import ActivityStopped
from gripkit.replay import bundle_agent_order, predict_over_trial, replay_on_rig, replay_summary
from gripkit.sim.rig import build_sim_rig, sim_limits
from tests.dataset_builder import downgrade_to_v1, small_protocol

PAIRS = 8
"""The protocol's planned opening steps per sub-trial (pairs_per_sub_trial); a sub-trial records more frames than
that (light contact in sub-trial 1, steps on until the object slides, frames past slip): counts come from the data."""
FPS = 25.0  # the simulated GelSight Mini's frame rate
COUNT_MM = 85.0 / 227  # one Robotiq 2F-85 position count


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("replay")
    protocol = small_protocol(folder, pairs=PAIRS)
    rig = build_sim_rig("wood_block", seed=1)
    try:
        run_collection(
            rig, CollectionRequest(material="wood", out=folder / "ds", seed=7, protocol_path=Path(protocol.source))
        )
    finally:
        rig.close()
    return folder / "ds"


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("weights")
    paths = {}
    for kind in ("two-agent", "single"):
        paths[kind] = folder / f"{kind}.npz"
        result = subprocess.run(
            [sys.executable, "-m", "gripkit.cli", "weights", "init", "--kind", kind, "--out", str(paths[kind])],
            capture_output=True, text=True, timeout=120,
        )
        assert result.returncode == 0, result.stderr
    return paths


def frames_json(dataset: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((dataset / "trial_001").glob("sub_*/frames.json"))]


def recorded_count(dataset: Path) -> int:
    """How many pairs trial_001 recorded, over all its sub-trials, as frames.json lists them."""
    return sum(len(raw["frames"]) for raw in frames_json(dataset))


# ---- summary ------------------------------------------------------------------------------------------------


def test_summary_matches_frames_json(dataset: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    summary = replay_summary(trial)
    written = frames_json(dataset)
    first_active = json.loads((dataset / "trial_001" / "trial.json").read_text())["first_active_agent"]
    assert [s.index for s in summary] == [1, 2, 3, 4]
    for s, raw in zip(summary, written, strict=True):
        frames = raw["frames"]
        assert s.status == "complete" and s.pairs == len(frames)
        assert s.active_agent == (first_active if s.index % 2 else 3 - first_active)
        # S: the widest opening step of the active gripper (the frames past slip lie beyond it)
        slip = round(max(f["measured_opening_mm"][s.active_agent - 1] for f in frames if f["phase"] == "open"), 2)
        assert s.label_mm == (raw["labels_mm"]["1"], raw["labels_mm"]["2"]) == (slip, slip)
        for i in (0, 1):
            measured = [f["measured_opening_mm"][i] for f in frames]
            assert s.opening_range_mm[i] == (min(measured), max(measured))
            assert s.slip_frames[i] == sum(f["slip"][i] for f in frames)
        active, stationary = s.active_agent - 1, 2 - s.active_agent
        assert s.slip_frames[active] >= 1 and s.slip_frames[stationary] == 0, "only the active gripper slips"
        low, high = s.opening_range_mm[active]
        assert high - low > 0.5, "the active gripper opened toward its slippage opening"
        # timestamps and counters tell the same story: each gap of k frame periods drops k - 1 frames
        for i in (0, 1):
            stamps = np.array([f["sensor_timestamps_s"][i] for f in frames])
            periods = np.round(np.diff(stamps) * FPS).astype(int)
            assert s.dropped_frames[i] == int((periods - 1).sum())
        spacing = np.concatenate([np.diff([f["sensor_timestamps_s"][i] for f in frames]) for i in (0, 1)])
        assert s.frame_spacing_median_s == pytest.approx(np.median(spacing))
        assert s.frame_spacing_max_s == pytest.approx(spacing.max())
        assert s.frame_spacing_median_s == pytest.approx(1 / FPS, abs=1e-6), "one pair per sensor frame"


def test_summary_of_an_interrupted_sub_trial(dataset: Path, tmp_path: Path) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    sub = next((copy / "trial_001").glob("sub_3_*"))
    meta = json.loads((sub / "frames.json").read_text())
    meta.update(status="interrupted", labels_mm=None, frames=meta["frames"][:3])
    (sub / "frames.json").write_text(json.dumps(meta))
    sub.rename(copy / "trial_001" / "sub_3_interrupted")
    third = replay_summary(open_dataset(copy).trial("trial_001"))[2]
    assert (third.index, third.status, third.pairs, third.label_mm) == (3, "interrupted", 3, None)


def test_a_format_1_copy_shows_relabelled_labels_and_targets(
    dataset: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    downgrade_to_v1(copy)
    raw = frames_json(copy)
    assert raw[0]["labels_mm"]["1"] != raw[0]["labels_mm"]["2"]  # format 1: the stationary gripper's own opening
    trial = open_dataset(copy).trial(1)
    predictions = predict_over_trial(trial, weights["two-agent"])
    for s, sub, frames in zip(replay_summary(trial), trial.sub_trials(), raw, strict=True):
        slip = frames["labels_mm"][str(s.active_agent)]
        assert s.label_mm == (slip, slip)
        rows = predictions.sub_trial == s.index
        # every frame's target, for both agents, by the default rule from the relabelled S: S less the margin
        targets = sub.targets_for(TargetSettings())
        assert targets.shape == (len(frames["frames"]), 2)
        np.testing.assert_allclose(targets, slip - TargetSettings().margin_counts * COUNT_MM, atol=1e-9)
        np.testing.assert_array_equal(predictions.label_mm[rows], targets)


# ---- predictions --------------------------------------------------------------------------------------------


def test_two_agent_predictions_match_the_controller_frame_by_frame(dataset: Path, weights: dict[str, Path]) -> None:
    from gripkit.control.encoder import TactileEncoder
    from gripkit.control.mpc.controller import load_mpc

    trial = open_dataset(dataset).trial("trial_001")
    predictions = predict_over_trial(trial, weights["two-agent"])
    mpc = load_mpc(weights["two-agent"])
    count = sum(len(sub.frames) for sub in trial.sub_trials())
    assert count == recorded_count(dataset)
    assert predictions.plan_mm.shape == (count, 2, mpc.horizon)
    assert predictions.target_mm.shape == predictions.error_mm.shape == (count, 2)
    assert np.isfinite(predictions.plan_mm).all() and np.isfinite(predictions.error_mm).all()
    np.testing.assert_array_equal(predictions.target_mm, predictions.plan_mm[:, :, -1])
    np.testing.assert_array_equal(predictions.error_mm, predictions.target_mm - predictions.label_mm)
    assert predictions.agent_order == (1, 2) and predictions.kind == "two-agent"

    encoder = TactileEncoder.from_bundle(mpc.bundle)
    row = 0
    for sub in trial.sub_trials():
        # v is the commanded opening's velocity over the capture times, as training feeds it
        fed = command_velocity_mm_s(np.array([r.commanded_opening_mm for r in sub.frames]),
                                    np.array([r.sensor_timestamps_s for r in sub.frames]))
        for k, record in enumerate(sub.frames):
            f = encoder.encode(list(sub.load_images(record.index)))
            np.testing.assert_array_equal(predictions.velocity_mm_s[row], fed[k])
            plan = mpc.plan(f, np.array(record.measured_opening_mm), fed[k])
            np.testing.assert_allclose(predictions.plan_mm[row], plan, atol=1e-9)
            np.testing.assert_array_equal(predictions.label_mm[row], sub.targets_mm[k])
            assert (predictions.sub_trial[row], predictions.frame[row]) == (sub.index, record.index)
            row += 1
    assert row == count
    rows = predictions.per_sub_trial()
    assert [r["sub_trial"] for r in rows] == [1, 2, 3, 4]
    first = np.abs(predictions.error_mm[predictions.sub_trial == 1]).mean(axis=0)
    assert rows[0]["mean_abs_error_mm"] == pytest.approx(list(first))


def test_single_agent_bundle_runs_on_each_gripper_alone(dataset: Path, weights: dict[str, Path]) -> None:
    from gripkit.control.encoder import TactileEncoder
    from gripkit.control.mpc.controller import load_mpc

    trial = open_dataset(dataset).trial("1")
    predictions = predict_over_trial(trial, weights["single"])
    mpc = load_mpc(weights["single"])
    encoder = TactileEncoder.from_bundle(mpc.bundle)
    assert predictions.plan_mm.shape == (recorded_count(dataset), 2, mpc.horizon) and predictions.kind == "single"
    first, sub = trial.sub_trials()[:2]
    record = sub.frames[5]
    row = len(first.frames) + 5
    assert (predictions.sub_trial[row], predictions.frame[row]) == (2, 5)
    images = sub.load_images(record.index)
    for agent in (1, 2):
        f = encoder.encode([images[agent - 1]])
        p, v = record.measured_opening_mm[agent - 1], predictions.velocity_mm_s[row, agent - 1]
        plan = mpc.plan(f, np.array([p]), np.array([v]))
        np.testing.assert_allclose(predictions.plan_mm[row, agent - 1], plan[0], atol=1e-9)


def test_swapped_agent_order_in_the_bundle_gives_the_same_per_gripper_targets(
    dataset: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    """The agents share parameters, so a bundle trained with agent 2 first must still predict gripper 1's target
    for gripper 1: images, openings and velocities go in swapped and the plan comes back unswapped."""
    with np.load(weights["two-agent"], allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    card = json.loads(str(arrays["model_card"]))
    card["agent_order"] = ["agent 2", "agent 1"]
    arrays["model_card"] = np.array(json.dumps(card))
    swapped_path = tmp_path / "swapped.npz"
    np.savez(swapped_path, **arrays)
    trial = open_dataset(dataset).trial("1")
    straight = predict_over_trial(trial, weights["two-agent"])
    swapped = predict_over_trial(trial, swapped_path)
    assert swapped.agent_order == (2, 1)
    np.testing.assert_allclose(swapped.plan_mm, straight.plan_mm, atol=1e-6)
    assert not np.allclose(straight.plan_mm[:, 0], straight.plan_mm[:, 1]), "the grippers' plans differ"


def test_agent_order_from_serials_names_or_default() -> None:
    rig = {"agents": [{"sensor": {"serial": "S-A"}}, {"sensor": {"serial": "S-B"}}]}
    card = {"agent_order": ["agent 1", "agent 2"], "sensor_serials": ["S-B", "S-A"]}
    assert bundle_agent_order("two-agent", card, rig) == ([2, 1], [])
    order, notes = bundle_agent_order("two-agent", {**card, "sensor_serials": ["X-1", "X-2"]}, rig)
    assert order == [1, 2] and "trained with sensors X-1, X-2" in notes[0] and "S-A, S-B" in notes[0]
    order, notes = bundle_agent_order("two-agent", {"agent_order": ["left", "right"], "sensor_serials": []}, rig)
    assert order == [1, 2] and "names no agents 1 and 2" in notes[0]
    assert bundle_agent_order("single", {"agent_order": ["agent 1"], "sensor_serials": ["S-B"]}, rig) == ([1, 2], [])
    # a recording whose two sensors report one serial cannot place them: never feed one sensor to both slots
    twin = {"agents": [{"sensor": {"serial": "S-A"}}, {"sensor": {"serial": "S-A"}}]}
    order, notes = bundle_agent_order("two-agent", {**card, "agent_order": ["agent 2", "agent 1"]}, twin)
    assert order == [2, 1] and "recorded with S-A, S-A" in notes[0]
    for broken in ({"agents": "S-A"}, {"agents": [None, "x"]}, {"agents": [{"sensor": "S-A"}, {}]}, ["rig"]):
        order, notes = bundle_agent_order("two-agent", card, broken)  # a hand-edited rig record
        assert order == [1, 2] and "trained with sensors S-B, S-A" in notes[0]


def test_null_velocities_are_zero_and_a_missing_opening_is_refused(
    dataset: Path, weights: dict[str, Path], tmp_path: Path
) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    path = next((copy / "trial_001").glob("sub_2_*")) / "frames.json"
    meta = json.loads(path.read_text())
    before = predict_over_trial(open_dataset(copy).trial("1"), weights["two-agent"])
    meta["frames"][3]["velocity_mm_s"] = [None, 1.5]
    path.write_text(json.dumps(meta))
    trial = open_dataset(copy).trial("1")
    predictions = predict_over_trial(trial, weights["two-agent"])
    row = len(trial.sub_trials()[0].frames) + 3
    assert (predictions.sub_trial[row], predictions.frame[row]) == (2, 3)
    # the controller is fed the commanded opening's velocity (as training is), never the recorded one: a null
    # recorded velocity reaches it as nothing at all, not as NaN
    assert np.isfinite(predictions.velocity_mm_s).all()
    np.testing.assert_array_equal(predictions.velocity_mm_s, before.velocity_mm_s)
    np.testing.assert_array_equal(predictions.plan_mm, before.plan_mm)
    assert predictions.notes == ()
    meta["frames"][4]["measured_opening_mm"] = [None, 38.0]
    path.write_text(json.dumps(meta))
    with pytest.raises(DataError, match=r"sub_2_.*frames.json: frame 4 has no measured opening"):
        predict_over_trial(open_dataset(copy).trial("1"), weights["two-agent"])


def test_a_bad_weights_file_is_refused_before_any_frame(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    with pytest.raises(ConfigError, match="does not exist"):
        predict_over_trial(trial, tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="not a readable .npz"):
        predict_over_trial(trial, tmp_path / "junk.npz")


# ---- on the rig ---------------------------------------------------------------------------------------------


def test_replay_on_the_simulated_rig_follows_the_recording(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    rig = build_sim_rig("wood_block", seed=1)
    try:
        result = replay_on_rig(trial, rig, tmp_path / "out")
    finally:
        rig.close()
    recorded = [f for raw in frames_json(dataset) for f in raw["frames"]]
    assert len(result.frames) == len(recorded) == sum(len(sub.frames) for sub in trial.sub_trials())
    for replayed, raw in zip(result.frames, recorded, strict=True):
        assert replayed.commanded_mm == pytest.approx(tuple(raw["commanded_opening_mm"]))
        assert replayed.clamped == (False, False)
        assert replayed.recorded_opening_mm == tuple(raw["measured_opening_mm"])
        assert max(map(abs, replayed.opening_error_mm)) <= COUNT_MM + 1e-6, "within one position count"
        assert all(np.isfinite(replayed.pixel_difference)) and min(replayed.pixel_difference) > 0
        for name, recorded_name in zip(replayed.files[:2], raw["files"], strict=True):
            fresh = cv2.imread(str(tmp_path / "out" / name))
            old = cv2.imread(str(next((dataset / "trial_001").glob(f"sub_{replayed.sub_trial}_*")) / recorded_name))
            assert fresh is not None and fresh.shape == old.shape
            assert np.abs(fresh.astype(int) - old.astype(int)).mean() == pytest.approx(
                replayed.pixel_difference[int(name.split("/")[1][0]) - 1], abs=1e-9
            )
        sheet = cv2.imread(str(tmp_path / "out" / replayed.files[2]))
        assert sheet.shape[0] > 2 * old.shape[0] and sheet.shape[1] > 2 * old.shape[1], "recorded | fresh, both sensors"
    first = [f for f in result.frames if f.sub_trial == 1]
    active = frames_json(dataset)[0]["active_agent"] - 1
    active_moves = [abs(f.opening_mm[active] - first[0].opening_mm[active]) for f in first]
    assert max(active_moves) > 0.5, "the active gripper really moved"
    stats = result.stats()
    assert stats["frames"] == len(recorded) and stats["clamped_commands"] == 0
    written = json.loads((tmp_path / "out" / "replay.json").read_text())
    assert written["frames"] == len(recorded) and len(written["per_frame"]) == len(recorded)


def test_commands_outside_the_rig_limits_are_clamped(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    ceiling = 38.9  # below the recorded slippage openings
    rig = build_sim_rig("wood_block", seed=1, limits=replace(sim_limits(), max_opening_mm=ceiling))
    try:
        result = replay_on_rig(trial, rig, tmp_path / "out")
    finally:
        rig.close()
    recorded = [f for raw in frames_json(dataset) for f in raw["frames"]]
    over = sum(c > ceiling for f in recorded for c in f["commanded_opening_mm"])
    assert over > 0
    assert result.stats()["clamped_commands"] == over
    assert all(c <= ceiling for f in result.frames for c in f.commanded_mm)
    assert all(o <= ceiling + COUNT_MM for f in result.frames for o in f.opening_mm)
    assert any("clamped" in note for note in result.notes)


def test_a_sensor_fault_mid_replay_puts_the_grippers_in_the_safe_state(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    rig = build_sim_rig("wood_block", seed=1, safe_state=SafeState.OPEN)

    def unplug(done: int, total: int, frame) -> None:
        if done == 5:
            rig.simulation.sensors[1].stall()

    try:
        with pytest.raises(ActivityStopped) as caught:
            replay_on_rig(trial, rig, tmp_path / "out", progress=unplug)
        message = str(caught.value)
        assert "\n" not in message and isinstance(caught.value.cause, SensorError)
        total = recorded_count(dataset)
        assert message.startswith(f"replay of trial_001 at sub-trial 1 frame 5 (5 of {total} replayed): ")
        assert "SIM2-0002" in message
        assert "grippers put in the 'open' safe state" in message
        for gripper in rig.grippers:
            assert gripper.status().requested_opening_mm == pytest.approx(gripper.limits.max_opening_mm, abs=0.5)
    finally:
        rig.close()


def test_ctrl_c_mid_replay_is_one_line_and_safe(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    rig = build_sim_rig("wood_block", seed=1, safe_state=SafeState.OPEN)

    def interrupt(done: int, total: int, frame) -> None:
        if done == 3:
            raise KeyboardInterrupt

    try:
        stopped = rf"at sub-trial 1 frame 3 \(3 of {recorded_count(dataset)} replayed\): stopped by the user"
        with pytest.raises(Interrupted, match=stopped) as caught:
            replay_on_rig(trial, rig, tmp_path / "out", progress=interrupt)
        assert caught.value.exit_code == 130 and "'open' safe state" in str(caught.value)
        for gripper in rig.grippers:
            assert gripper.status().requested_opening_mm == pytest.approx(gripper.limits.max_opening_mm, abs=0.5)
    finally:
        rig.close()
    assert len(list((tmp_path / "out").glob("sub_1_*/compare_f*.png"))) == 3


def test_replay_output_never_goes_inside_the_dataset(dataset: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    rig = build_sim_rig("wood_block", seed=1)
    try:
        with pytest.raises(UsageError, match="inside the dataset"):
            replay_on_rig(trial, rig, dataset / "replay")
    finally:
        rig.close()
    assert not (dataset / "replay").exists()


def test_plot_of_the_trial_with_predictions(dataset: Path, weights: dict[str, Path], tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    predictions = predict_over_trial(trial, weights["two-agent"])
    path = plot_trial(trial, tmp_path / "trial.png", predictions=predictions)
    image = cv2.imread(str(path))
    assert image is not None and image.shape[1] == 1200  # 12 in at 100 dpi
    panels = [ax.get_label() for ax in trial_figure(trial, predictions=predictions).axes]
    assert panels[0] == "openings" and "error" in panels


def test_an_earlier_replay_is_not_overwritten_unasked(dataset: Path, tmp_path: Path) -> None:
    """A replay's fresh frames are a rig session's worth: a second replay into the same folder is refused before
    any gripper moves, unless forced; an interrupted replay's frames count too."""
    trial = open_dataset(dataset).trial("1")
    out = tmp_path / "out"
    rig = build_sim_rig("wood_block", seed=1)
    try:
        replay_on_rig(trial, rig, out)
        before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
        with pytest.raises(UsageError, match=r"already holds a replay \(.*replay.json\)"):
            replay_on_rig(trial, rig, out)
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
        (out / "replay.json").unlink()  # as an interrupted replay leaves it: frames, no summary
        with pytest.raises(UsageError, match="already holds a replay"):
            replay_on_rig(trial, rig, out)
        assert replay_on_rig(trial, rig, out, force=True).frames
    finally:
        rig.close()
