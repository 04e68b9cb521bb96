"""Nothing is recorded as a complete trial unless both grippers hold something after the grasp."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gripkit.collect.grasp import shows_contact
from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.dataset.protocol import load_materials
from gripkit.drivers.base import TactileFrame, TactileSensor
from gripkit.errors import ConfigError, GripkitError
from gripkit.sim.rig import build_sim_rig
from gripkit.sim.snapshot import render_snapshot
from tests.test_collect_sim import assert_one_line_error, gripkit


@pytest.mark.parametrize(
    ("args", "why"),
    [
        (("--material", "wood", "--object", "empty"), "no object in the world"),
        (("--material", "wood", "--initial-width", "44", "--slip-width", "45.5"), "wider than the 40 mm block"),
    ],
)
def test_a_grasp_on_nothing_stops_the_trial_before_it_records(tmp_path: Path, args: tuple[str, ...], why: str) -> None:
    out = tmp_path / "ds"
    result = gripkit("collect", "--sim", *args, "--trials", "2", "--out", str(out), "-q")
    assert result.returncode == 3, why
    assert_one_line_error(
        result, "agent 1 gripper", "nothing between agent 1's fingers", "px changed",
        "place the wood object, or check initial_width_mm (--initial-width); nothing of this trial is marked complete",
    )
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and trial["sub_trials"] == []
    assert not (out / "trial_002").exists(), "the session stops at the first unconfirmed grasp"


def test_the_frame_check_tells_a_light_touch_from_nothing() -> None:
    """The simulated gel block at its initial width against an open-fingers frame, on both sensors."""
    open_frames = render_snapshot("gel_block", 60.0)
    touching = render_snapshot("gel_block", load_materials()["gel"].initial_width_mm)
    still_open = render_snapshot("gel_block", 50.0)  # the fingers elsewhere, nothing pressed
    half = open_frames.shape[1] // 2
    for side in (slice(None, half), slice(half, None)):
        reference = np.ascontiguousarray(open_frames[:, side])
        assert shows_contact(np.ascontiguousarray(touching[:, side]), reference)
        assert not shows_contact(np.ascontiguousarray(still_open[:, side]), reference)
        assert not shows_contact(np.zeros_like(reference), reference)  # the old check's "contact": all changed


class DeadAfterReference(TactileSensor):
    """A real simulated sensor that fails once its reference is taken: every frame read after it is black,
    white, the same picture, or the picture moved 16 px (a camera that died, went blind, stalled or moved)."""

    def __init__(self, inner: TactileSensor, fault: str) -> None:
        self.inner, self.fault = inner, fault
        self.serial, self.frame_size = inner.serial, inner.frame_size
        self._stuck: np.ndarray | None = None

    def _failed(self, frame: TactileFrame) -> TactileFrame:
        image = frame.image
        if self.fault == "dark":
            image = np.zeros_like(image)
        elif self.fault == "saturated":
            image = np.full_like(image, 255)
        elif self.fault == "frozen":
            self._stuck = image if self._stuck is None else self._stuck
            image = self._stuck.copy()
        else:
            image = np.roll(image, 16, axis=1)
        return TactileFrame(image=image, timestamp_s=frame.timestamp_s, counter=frame.counter, serial=frame.serial)

    def start(self) -> None:
        self.inner.start()

    def read_latest(self, timeout_s: float = 1.0) -> TactileFrame:
        return self._failed(self.inner.read_latest(timeout_s))

    def read_next(self, after_counter: int, timeout_s: float = 1.0) -> TactileFrame:
        return self._failed(self.inner.read_next(after_counter, timeout_s))

    def capture_reference(self, frames: int = 10) -> np.ndarray:
        return self.inner.capture_reference(frames)

    @property
    def reference(self) -> np.ndarray:
        return self.inner.reference

    @property
    def dropped_frames(self) -> int:
        return self.inner.dropped_frames

    @property
    def duplicate_frames(self) -> int:
        return self.inner.duplicate_frames

    def close(self) -> None:
        self.inner.close()


@pytest.mark.parametrize(("fault", "words"), [("dark", "dark frame"), ("saturated", "saturated or blank frame"),
                                              ("frozen", "frozen frame"), ("moved", "the whole view moved by (+16, ")])
def test_a_sensor_that_fails_after_its_reference_stops_the_trial_naming_it(
    tmp_path: Path, fault: str, words: str
) -> None:
    """The gripper stopped on the block (gOBJ) and the old check counted any change as contact: a dead sensor
    recorded a complete trial. Now the trial stops at the grasp with one line naming the sensor and what it saw."""
    rig = build_sim_rig("wood_block", seed=1)
    rig.sensors = (rig.sensors[0], DeadAfterReference(rig.sensors[1], fault))
    out = tmp_path / "ds"
    try:
        with pytest.raises(GripkitError) as raised:
            run_collection(rig, CollectionRequest(material="wood", out=out, trials=2, seed=7),
                           place_object=rig.place_object)
    finally:
        rig.close()
    message = str(raised.value)
    assert "\n" not in message and f"agent 2 sensor {rig.sensors[1].serial}: {words}" in message, message
    assert "nothing of this trial is marked complete" in message
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and all(s["status"] != "complete" for s in trial["sub_trials"])
    assert not (out / "trial_002").exists()


def test_a_camera_that_delivers_one_frame_twice_is_not_a_stalled_one(tmp_path: Path) -> None:
    """The Mini (and the simulated sensor, whose noise can repeat) may deliver a frame twice; only a run of
    identical frames is a stalled camera."""
    rig = build_sim_rig("wood_block", seed=1)
    rig.sensors[1].inject_faults(duplicate_every=2)
    try:
        run_collection(rig, CollectionRequest(material="wood", out=tmp_path / "ds", trials=1, seed=7),
                       place_object=rig.place_object)
    finally:
        rig.close()
    assert json.loads((tmp_path / "ds" / "trial_001" / "trial.json").read_text())["status"] == "complete"


def test_a_foam_grasp_on_nothing_is_refused_at_the_grasp(tmp_path: Path) -> None:
    """Issue 19 item 5: `collect --sim -m foam --object empty` recorded complete 4/4 while the foam preset turned
    the grasp check off; with the check on (the simulated foam shows its imprint) it stops at the grasp."""
    assert load_materials()["foam"].grasp_check is True
    out = tmp_path / "f"
    result = gripkit("collect", "--sim", "--material", "foam", "--object", "empty", "--trials", "1", "--out",
                     str(out), "-q")
    assert result.returncode == 3
    assert_one_line_error(result, "nothing between agent 1's fingers", "px changed")
    assert json.loads((out / "trial_001" / "trial.json").read_text())["status"] == "interrupted"


def test_grasp_check_must_be_a_bool(tmp_path: Path) -> None:
    presets = tmp_path / "m.toml"
    presets.write_text(
        '[wood]\ndescription = "w"\ninitial_width_mm = 38.3\nslip_opening_mm = 39.9\ngrasp_check = "no"\n'
    )
    with pytest.raises(ConfigError, match="grasp_check"):
        load_materials(presets)



def test_validate_flags_complete_sub_trials_that_show_no_contact(tmp_path: Path) -> None:
    """A presets file that turns the grasp check off, on a rig that cannot tell slip (a real one: no slip probe),
    records a grasp on nothing as complete; validate then says so per sub-trial, and exits 1. On the simulated
    rig the world's probe refuses such a trial at its first opening step."""
    presets = tmp_path / "m.toml"
    presets.write_text('[wood]\ndescription = "w"\ninitial_width_mm = 38.3\nslip_opening_mm = 39.9\n'
                       'sim_object = "wood_block"\ngrasp_check = false\n')
    out = tmp_path / "ds"
    refused = gripkit("collect", "--sim", "--material", "wood", "--materials", str(presets), "--object", "empty",
                      "--trials", "1", "--out", str(tmp_path / "refused"), "-q")
    assert refused.returncode == 3 and "nothing held at the first opening step" in refused.stderr
    rig = build_sim_rig("empty")
    try:  # the routine of a real rig: no slip probe
        run_collection(rig, CollectionRequest(material="wood", out=out, trials=1, seed=1, materials_path=presets))
    finally:
        rig.close()
    result = gripkit("dataset", "validate", str(out))
    assert result.returncode == 1
    flagged = [line for line in result.stdout.splitlines() if "no sensor shows contact in any of its" in line]
    assert len(flagged) == 4 and all("was anything held?" in line for line in flagged)  # one per sub-trial
    good = tmp_path / "good"
    assert gripkit("collect", "--sim", "--material", "wood", "--trials", "1", "--out", str(good), "-q").returncode == 0
    assert gripkit("dataset", "validate", str(good)).returncode == 0
