"""The lift step: parsed from the rig file, run as a prompt or as commands with their exit codes and time-out
checked, and called by the routine between grasp and sub-trials, then after them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.dataset.protocol import load_materials
from gripkit.errors import ConfigError, DeviceError
from gripkit.guard import ActivityStopped
from gripkit.rig.config import parse_rig
from gripkit.rig.lift import LiftConfig, LiftMode, LiftStep, parse_lift
from gripkit.sim.rig import build_sim_rig

SOURCE = Path("lab.toml")
PY = sys.executable


def test_the_rig_file_lift_table() -> None:
    assert parse_lift({}, SOURCE) == LiftConfig(LiftMode.PROMPT)
    cfg = parse_lift({"mode": "command", "lift_command": "arm up", "lower_command": "arm down", "timeout_s": 5},
                     SOURCE)
    assert cfg.mode is LiftMode.COMMAND and cfg.lift_command == "arm up" and cfg.timeout_s == 5.0
    rig = {"agent1": {"gripper": {"port": "/dev/ttyUSB0"}, "sensor": {"serial": "A"}},
           "agent2": {"gripper": {"port": "/dev/ttyUSB1"}, "sensor": {"serial": "B"}}, "lift": {"mode": "none"}}
    assert parse_rig(rig, SOURCE).lift.mode is LiftMode.NONE


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ({"mode": "crane"}, "lift.mode must be one of prompt, command, none, got 'crane'"),
        ({"mode": "command", "lift_command": "up"}, "needs lift.lower_command"),
        ({"mode": "command", "lift_command": "", "lower_command": "x"}, "lift.lift_command must be a text, got ''"),
        ({"timeout_s": 0}, "lift.timeout_s must be a number > 0 and <= 600 s, got 0"),
        ({"timeout_s": float("nan")}, "lift.timeout_s"),
        ({"timeout_s": 1e300}, "lift.timeout_s"),
        ({"mode": "command", "lift_command": "up 'unclosed", "lower_command": "x"}, "cannot be split"),
        ({"speed": 3}, "unknown key lift.speed; allowed: mode, lift_command, lower_command, timeout_s"),
    ],
)
def test_a_bad_lift_table_is_one_line_naming_the_key(table: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match="lab.toml") as error:
        parse_lift(table, SOURCE)
    assert needle in str(error.value) and "\n" not in str(error.value)


def command_step(lift: str, lower: str = "true", timeout_s: float = 10.0) -> LiftStep:
    return LiftStep(LiftConfig(LiftMode.COMMAND, lift, lower, timeout_s))


def test_commands_run_and_their_failures_are_one_line() -> None:
    command_step(f"{PY} -c 'pass'").lift()
    with pytest.raises(DeviceError, match=r"exited 3: arm stalled"):
        command_step(f"{PY} -c 'import sys; print(\"arm stalled\", file=sys.stderr); sys.exit(3)'").lift()
    with pytest.raises(DeviceError, match="did not finish within 0.5 s"):
        command_step(f"{PY} -c 'import time; time.sleep(5)'", timeout_s=0.5).lift()
    with pytest.raises(DeviceError, match="program not found"):
        command_step("/nonexistent/arm-lift").lift()


def test_a_prompt_waits_for_the_operator_and_refuses_without_a_terminal() -> None:
    answers = []
    step = LiftStep(LiftConfig(LiftMode.PROMPT), ask=answers.append)
    step.lift()
    step.lower()
    assert answers == ["", ""]
    with pytest.raises(ConfigError, match="not a terminal"):
        step.check_usable(interactive=False)
    step.check_usable(interactive=True)

    def closed(_: str) -> str:
        raise EOFError

    with pytest.raises(DeviceError, match="stdin closed"):
        LiftStep(LiftConfig(LiftMode.PROMPT), ask=closed).lift()


class Recorder:
    """A lift that notes when the routine calls it, against the frames already recorded."""

    def __init__(self, out: Path) -> None:
        self.out, self.calls = out, []

    def _pairs(self) -> int:
        return sum(1 for _ in self.out.glob("trial_*/sub_*/1_*.png"))

    def lift(self) -> None:
        self.calls.append(("lift", self._pairs()))

    def lower(self) -> None:
        self.calls.append(("lower", self._pairs()))


def test_the_routine_lifts_after_the_grasp_and_lowers_after_the_sub_trials(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig(load_materials()["wood"].sim_object, seed=1)
    lift = Recorder(out)
    try:
        run_collection(rig, CollectionRequest(material="wood", out=out, trials=2, seed=7),
                       place_object=rig.place_object, lift=lift)
    finally:
        rig.close()
    # each trial's pairs (its light-contact frames included) are all written after its lift and before its lowering
    first, second = (sum(1 for _ in (out / name).glob("sub_*/1_*.png")) for name in ("trial_001", "trial_002"))
    assert first > 4 * 25 and second > 4 * 25
    assert lift.calls == [("lift", 0), ("lower", first), ("lift", first), ("lower", first + second)]


def test_a_failed_lift_keeps_the_trial_interrupted(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block", seed=1)
    try:
        with pytest.raises(ActivityStopped, match="lift command"):
            run_collection(rig, CollectionRequest(material="wood", out=out, trials=1, seed=7),
                           place_object=rig.place_object, lift=command_step(f"{PY} -c 'exit(1)'"))
    finally:
        rig.close()
    assert '"status": "interrupted"' in (out / "trial_001" / "trial.json").read_text()


def test_a_failed_lowering_after_a_complete_trial_says_so(tmp_path: Path) -> None:
    """The stop line names where the routine was: the trial is written and complete, the lift failed after it
    (not "in sub-trial 4", which would send the operator looking for a half-written sub-trial)."""
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block", seed=1)
    try:
        with pytest.raises(ActivityStopped, match=r"^collection after trial_001 \(complete\), lowering the lift: "):
            run_collection(rig, CollectionRequest(material="wood", out=out, trials=1, seed=7),
                           place_object=rig.place_object, lift=command_step(f"{PY} -c 'pass'", f"{PY} -c 'exit(1)'"))
    finally:
        rig.close()
    assert '"status": "complete"' in (out / "trial_001" / "trial.json").read_text()
