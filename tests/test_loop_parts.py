"""The closed loop's parts on their own: settings, the tick grid, the grasp judge and its verdict, the ground-truth
observer, the tick log and the timed controller step. No rig: time is a `SimClock`, the world a script of
states, the controllers the real ones on blank frames. `test_loop.py` runs them together on the simulated rig.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import FrozenInstanceError
from typing import Any

import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.factory import make_controller
from gripkit.control.loop import ControlLoopError, Ending, GraspCriteria, LoopSettings, Outcome, Phase
from gripkit.control.loop.judge import GraspJudge, verdict
from gripkit.control.loop.schedule import TickGrid
from gripkit.control.loop.step import ControllerStep
from gripkit.control.loop.ticklog import TickLog, error_json
from gripkit.control.loop.truth import AgentTruth, GroundTruthReport, TruthObserver, WorldTruth
from gripkit.errors import UsageError

BLANK = [np.zeros((240, 320, 3), np.uint8)] * 2


# --------------------------------------------------------------------------- settings
def test_settings_are_frozen_and_refuse_what_no_run_can_do() -> None:
    settings = LoopSettings(duration_s=2.0)
    with pytest.raises(FrozenInstanceError):
        settings.duration_s = 3.0  # type: ignore[misc]
    assert settings.criteria == GraspCriteria() and settings.approaching
    assert not LoopSettings(approach_speed_mm_s=0.0).approaching
    assert settings.margin_s(0.04) == 0.04 and LoopSettings(overrun_margin_s=0.5).margin_s(0.04) == 0.5
    for bad, message in (
        ({"duration_s": 0.0}, r"^loop setting duration_s must be a number > 0 and <= 86400 s, got 0.0$"),
        ({"duration_s": math.inf}, "loop setting duration_s must be a number > 0 and <= 86400 s, got inf"),
        ({"grasp_timeout_s": -1.0}, "loop setting grasp_timeout_s must be a number > 0 and <= 600 s, got -1.0"),
        ({"frame_timeout_s": 0.0}, "loop setting frame_timeout_s must be a number > 0 s, got 0.0"),
        ({"approach_speed_mm_s": math.nan}, "loop setting approach_speed_mm_s must be a number >= 0 mm/s, got nan"),
    ):
        with pytest.raises(UsageError, match=message):
            LoopSettings(**bad)


# --------------------------------------------------------------------------- the tick grid
def test_the_grid_plans_slots_on_the_clock_and_skips_those_a_late_tick_missed() -> None:
    clock = SimClock(10.0)
    grid = TickGrid(clock, 0.1, 1.0, first_tick=7)
    planned = []
    for _ in range(3):
        planned.append((grid.wait(), grid.planned_s))
        grid.end_tick()
    assert [t for t, _ in planned] == [7, 8, 9]
    assert [p for _, p in planned] == pytest.approx([10.0, 10.1, 10.2])
    assert clock.now() == pytest.approx(10.2) and grid.missed == 0

    tick = grid.wait()
    clock.advance(0.25)  # the tick takes two and a half periods
    grid.end_tick()
    assert tick == 10 and grid.missed == 1
    assert grid.wait() == 12 and grid.planned_s == pytest.approx(10.5)  # slot 11 skipped, not caught up
    assert grid.missed == 2 and grid.ticks == 5


def test_a_tick_later_than_the_margin_trips_the_watchdog() -> None:
    clock = SimClock()
    grid = TickGrid(clock, 0.04, 0.02, first_tick=0)
    grid.wait()
    clock.advance(0.07)
    with pytest.raises(ControlLoopError, match=r"overran its 40 ms period by 30\.0 ms \(more than the 20 ms margin\)"):
        grid.end_tick()


# --------------------------------------------------------------------------- the grasp judge
def judge_ticks(
    judge: GraspJudge, contact: Any, openings: Any, *, period_s: float = 0.1, until_s: float = 10.0
) -> tuple[list[tuple[float, Phase]], Ending | None]:
    """Feed the judge one tick per period (contact and openings as functions of the time) until it ends."""
    phases = []
    for k in range(1, round(until_s / period_s) + 1):
        now = judge.t0_s + k * period_s
        ending = judge.update(now, contact(now), openings(now))
        phases.append((now, judge.phase))
        if ending is not None:
            return phases, ending
    return phases, None


def test_a_steady_grasp_becomes_the_hold_after_one_window_and_is_held_for_the_hold_time() -> None:
    judge = GraspJudge(GraspCriteria(), t0_s=100.0, hold_s=2.0, grasp_timeout_s=5.0)
    phases, ending = judge_ticks(judge, lambda t: [True, True], lambda t: [40.0, 39.5])
    assert ending == Ending.held() and ending.text == "held" and ending.outcome is Outcome.HELD
    first_hold = next(t for t, phase in phases if phase is Phase.HOLD)
    assert first_hold == pytest.approx(100.6)  # the window of 0.5 s is full at the sixth tick
    assert judge.stable_after_s == pytest.approx(0.6)
    assert phases[-1][0] == pytest.approx(100.6 + 2.0) and judge.held_s(phases[-1][0]) == pytest.approx(2.0)
    assert judge.opening_difference_mm == pytest.approx(0.5)


def test_openings_that_keep_moving_are_no_stable_grasp() -> None:
    judge = GraspJudge(GraspCriteria(), t0_s=0.0, hold_s=2.0, grasp_timeout_s=3.0)
    phases, ending = judge_ticks(judge, lambda t: [True, True], lambda t: [40.0 - 3.0 * t, 40.0])
    assert ending is not None and ending.outcome is Outcome.NO_STABLE_GRASP
    assert ending.text == "no stable grasp within 3 s" and phases[-1][0] == pytest.approx(3.0)
    assert judge.stable_after_s is None and judge.held_s(3.0) == 0.0 and judge.opening_difference_mm is None


def test_a_gripper_out_of_contact_for_a_window_loses_the_grasp() -> None:
    judge = GraspJudge(GraspCriteria(), t0_s=0.0, hold_s=5.0, grasp_timeout_s=3.0)
    _, ending = judge_ticks(judge, lambda t: [True, t < 1.5], lambda t: [40.0, 40.0])
    assert ending is not None and ending.outcome is Outcome.GRASP_LOST
    assert ending.text == "grasp lost: agent 2 out of contact after 1.40 s of hold"
    # evaluate's loop: the watch only hands over to the hold, the world's truth judges what follows
    judge = GraspJudge(GraspCriteria(), t0_s=0.0, hold_s=5.0, grasp_timeout_s=3.0, end_on_contact_loss=False)
    _, ending = judge_ticks(judge, lambda t: [True, t < 1.5], lambda t: [40.0, 40.0])
    assert ending is not None and ending.outcome is Outcome.HELD


def report(**changes: Any) -> GroundTruthReport:
    fields: dict[str, Any] = dict(
        slip_mm=(0.0, 0.0), slip_during_hold_mm=(0.1, 0.0), max_force_n=(3.0, 3.0), damaged=False, dropped=False,
        object_name="wood_block",
    )
    return GroundTruthReport(**(fields | changes))


def test_the_verdict_is_success_only_for_a_hold_the_ground_truth_does_not_contradict() -> None:
    criteria = GraspCriteria()
    lost = Ending.grasp_lost(1, 0.5)
    assert verdict(Ending.held(), None, criteria) == (True, "held")
    assert verdict(lost, None, criteria) == (False, lost.text)
    assert verdict(Ending.held(), report(), criteria) == (True, "held")
    assert verdict(Ending.held(), report(dropped=True, damaged=True), criteria) == (
        False, "dropped, damaged (ground truth)"
    )
    slipped = report(slip_during_hold_mm=(0.2, 0.61))
    assert verdict(lost, slipped, criteria) == (False, f"{lost.text}; slipped 0.61 mm during the hold (ground truth)")


# --------------------------------------------------------------------------- the ground truth
class ScriptedWorld:
    """The simulated world's `ground_truth()` as a script of states, one a call."""

    def __init__(self, states: list[tuple[bool, float, float]]) -> None:
        self.states = states  # (dropped, force on agent 1 in N, slip of agent 2 in mm)
        self.calls = 0

    def __call__(self) -> WorldTruth:
        dropped, force, slip = self.states[min(self.calls, len(self.states) - 1)]
        self.calls += 1
        agents = (AgentTruth(True, force, False, 0.0, False), AgentTruth(True, 1.0, False, slip, False))
        return WorldTruth(agents=agents, held=not dropped, dropped=dropped, damaged=False, object_name="banana")


def test_the_truth_observer_logs_part_of_the_world_and_keeps_what_the_report_needs() -> None:
    world = ScriptedWorld([(False, 2.0, 0.1), (False, 7.5, 0.2), (True, 4.0, 0.9), (False, 1.0, 1.0)])
    truth = TruthObserver(world)
    assert truth.report() is None, "nothing observed yet"
    first = truth.observe()
    assert set(first) == {"held", "dropped", "damaged", "agents"}
    assert set(first["agents"][0]) == {"in_contact", "normal_force_n", "slipping", "slip_mm", "damaged"}
    truth.observe()
    truth.mark_hold()  # the hold begins at a slip of 0.2 mm
    truth.observe()
    truth.observe()
    assert truth.report() == GroundTruthReport(
        slip_mm=(0.0, 1.0), slip_during_hold_mm=(0.0, pytest.approx(0.8)), max_force_n=(7.5, 1.0), damaged=False,
        dropped=True, object_name="banana",
    )


def test_without_a_hold_there_is_no_slip_during_the_hold() -> None:
    truth = TruthObserver(ScriptedWorld([(False, 2.0, 0.3)]))
    truth.observe()
    result = truth.report()
    assert result is not None and result.slip_during_hold_mm is None and result.slip_mm == (0.0, 0.3)


# --------------------------------------------------------------------------- the tick log
def test_the_log_writes_one_json_object_a_line_with_phases_as_their_strings() -> None:
    stream = io.StringIO()
    log = TickLog(stream)
    log.write(error_json(3, Phase.APPROACH, "stopped"))
    log.write({"type": "tick", "plan_mm": [[1.0, math.nan], [math.inf, 2.0]]})
    log.close()
    assert not stream.closed, "a stream handed in is the caller's to close"
    lines = stream.getvalue().splitlines()
    assert lines[0] == '{"type":"error","tick":3,"phase":"approach","message":"stopped"}'
    assert json.loads(lines[1]) == {"type": "tick", "plan_mm": [[1.0, None], [None, 2.0]]}
    assert [p.value for p in Phase] == ["start", "approach", "grasp", "hold"]


def test_a_log_that_cannot_be_opened_is_refused(tmp_path: Any) -> None:
    with pytest.raises(UsageError, match="cannot write the control log .*missing"):
        TickLog(tmp_path / "missing" / "run.jsonl")


# --------------------------------------------------------------------------- the controller step
class Wall:
    """A wall clock that moves 1 s at every reading, so timed stretches count the readings."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def test_the_learned_controller_step_returns_its_targets_plan_and_encode_time() -> None:
    controller = make_controller(ControllerKind.TWO_AGENT, weights=init_weights("two-agent"))
    with ControllerStep(controller, wall=Wall()) as step:
        out = step(BLANK, np.array([40.0, 40.0]), np.zeros(2))
        assert out.encode_s == 1.0, "one encoder call, timed"
        again = step(BLANK, np.array([40.0, 40.0]), np.zeros(2))
        assert again.encode_s == 1.0, "each step times its own encoding"
    assert out.targets_mm.shape == (2,) and out.plan_mm is not None and np.shape(out.plan_mm) == (2, 15)
    assert out.targets_mm == pytest.approx(out.plan_mm[:, 0])
    assert "encode" not in vars(controller.encoder) and "encode_batch" not in vars(controller.encoder)


def test_a_baseline_step_times_its_contact_areas_and_a_pd_has_no_plan() -> None:
    pd = make_controller(ControllerKind.PD, references=BLANK, dt_s=0.04)
    with ControllerStep(pd, wall=Wall()) as step:
        out = step(BLANK, np.array([40.0, 40.0]), np.zeros(2))
    assert out.encode_s == 1.0 and out.plan_mm is None and out.targets_mm.shape == (2,)
    assert "contact_areas" not in vars(pd)
