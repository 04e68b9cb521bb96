"""The demo weights that ship in the package: trained bundles of both kinds, the default of the simulated
commands, announced in one line, refused on a real rig and reported in one line when missing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gripkit.control.bundle import shipped
from gripkit.control.bundle.shipped import DEMO_FILES, demo_weights_path
from gripkit.control.bundle.weights import load_weights
from gripkit.control.mpc.controller import TactileMPC
from gripkit.errors import ConfigError
from tests.test_cli_control import assert_one_line_error, read_log, run_in_process

NOTE = "gripkit: note: no weights given: {} runs the shipped demo weights"


@pytest.mark.parametrize("kind", sorted(DEMO_FILES))
def test_both_kinds_ship_trained_on_simulated_frames(kind: str) -> None:
    bundle = load_weights(demo_weights_path(kind))  # every array checked, as for any weights file
    card = bundle.model_card
    assert bundle.kind == kind and card["trained_by"] == "gripkit train" and card["backbone"] == "small"
    assert card["simulated_data"] is True and "will not transfer to a real Mini" in card["notes"]
    # the build script's training materials; none of the five test objects of Table III
    assert {Path(d).name for d in card["datasets"]} == {"wood", "gel", "foam", "hard_rubber", "dowel", "soft_rod",
                                                        "bag", "empty"}
    assert card["targets"] == {"target_rule": "margin", "target_margin_counts": 2.0}
    TactileMPC(bundle)  # and the runtime builds its controller from it


def test_run_controller_sim_defaults_to_them_and_says_so(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = tmp_path / "run.jsonl"
    _, _, err = run_in_process(capsys, "run-controller", "--sim", "--object", "wood_block", "--hold", "1",
                               "--log", str(log), "--json")
    assert err.splitlines()[0].startswith(NOTE.format("two-agent")), err
    start = read_log(log)[0]
    assert Path(start["weights"]) == demo_weights_path("two-agent")
    assert start["model_card"]["simulated_data"] is True


def test_replay_of_a_simulated_trial_runs_them(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "ds"
    assert run_in_process(capsys, "collect", "--sim", "--material", "wood", "--trials", "1", "--out", str(out),
                          "-q", "--seed", "1")[0] == 0
    code, stdout, err = run_in_process(capsys, "replay", "trial_001", "--dataset", str(out), "--json")
    assert code == 0 and err.startswith(NOTE.format("two-agent")), err
    predictions = json.loads(stdout)["predictions"]
    assert predictions is not None and predictions["kind"] == "two-agent"


def test_a_missing_demo_file_is_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(shipped, "DEMO_DIR", tmp_path)
    with pytest.raises(ConfigError, match="missing from this install"):
        demo_weights_path("single")
    code, _, err = run_in_process(capsys, "run-controller", "--sim", "--controller", "single", "--object",
                                  "wood_block", "--log", str(tmp_path / "x.jsonl"))
    assert_one_line_error(code, err, "shipped single demo weights are missing", "build_demo_weights.py")
    assert not (tmp_path / "x.jsonl").exists()


def test_sim_trained_weights_on_a_real_rig_warn_before_anything_opens(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no gripkit.toml: the run stops at the rig, after the warning
    code, _, err = run_in_process(capsys, "run-controller", "--weights", str(demo_weights_path("two-agent")))
    warning, error = err.strip().splitlines()
    assert warning.startswith("gripkit: warning: ") and "trained on simulated frames only" in warning
    assert code == 2 and error.startswith("gripkit: error: no rig to run on")
