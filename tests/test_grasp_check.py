"""Nothing is recorded as a complete trial unless both grippers hold something after the grasp."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gripkit.collect.grasp import GRASP_MIN_PX, tactile_change_px
from gripkit.collect.protocol import load_materials
from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.errors import ConfigError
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
        result, "agent 1 gripper", "nothing between agent 1's fingers", "px changed", "--initial-width"
    )
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and trial["sub_trials"] == []
    assert not (out / "trial_002").exists(), "the session stops at the first unconfirmed grasp"


def test_the_threshold_tells_a_light_touch_from_nothing() -> None:
    """The simulated gel block at its initial width against an open-fingers frame, on both sensors."""
    open_frames = render_snapshot("gel_block", 60.0)
    touching = render_snapshot("gel_block", load_materials()["gel"].initial_width_mm)
    still_open = render_snapshot("gel_block", 50.0)  # the fingers elsewhere, nothing pressed
    half = open_frames.shape[1] // 2
    for side in (slice(None, half), slice(half, None)):
        assert tactile_change_px(np.ascontiguousarray(touching[:, side]), open_frames[:, side]) >= 5 * GRASP_MIN_PX
        assert tactile_change_px(np.ascontiguousarray(still_open[:, side]), open_frames[:, side]) < GRASP_MIN_PX // 4


def test_a_material_nothing_can_confirm_records_with_the_check_off(tmp_path: Path) -> None:
    assert load_materials()["foam"].grasp_check is False
    result = gripkit("collect", "--sim", "--material", "foam", "--trials", "1", "--out", str(tmp_path / "f"), "-q")
    assert result.returncode == 0, result.stderr


def test_grasp_check_must_be_a_bool(tmp_path: Path) -> None:
    presets = tmp_path / "m.toml"
    presets.write_text(
        '[wood]\ndescription = "w"\ninitial_width_mm = 38.3\nslip_opening_mm = 39.9\ngrasp_check = "no"\n'
    )
    with pytest.raises(ConfigError, match="grasp_check"):
        load_materials(presets)



def test_validate_flags_complete_sub_trials_that_show_no_contact(tmp_path: Path) -> None:
    """A presets file that turns the grasp check off, on a rig that cannot tell slip (a real one: no slip probe),
    records a grasp on nothing as complete; validate then says so per sub-trial and agent, and exits 1. On the
    simulated rig the world's probe refuses such a trial at its first opening step."""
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
    flagged = [line for line in result.stdout.splitlines() if "no frame shows contact" in line]
    assert len(flagged) == 8 and all("was anything held?" in line for line in flagged)  # 4 sub-trials × 2 agents
    good = tmp_path / "good"
    assert gripkit("collect", "--sim", "--material", "wood", "--trials", "1", "--out", str(good), "-q").returncode == 0
    assert gripkit("dataset", "validate", str(good)).returncode == 0
