"""The closed loop on the simulated rig: every controller, the clamp, the watchdog and the tick log.

The rig is the real one from the loop's point of view: the production Robotiq driver speaks Modbus RTU over
TCP to emulated grippers, the sensors render the shared world. Faults are injected into the emulators and
the simulated sensors from the loop's own `on_tick` hook; time is the rig's free-running `SimClock`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder import TactileEncoder
from gripkit.control.factory import make_controller
from gripkit.control.learned import LearnedMPCController
from gripkit.control.loop import (
    ControlLoopError,
    GraspCriteria,
    LoopSettings,
    TactileContact,
    TickRecord,
    WorldTruth,
    run_closed_loop,
)
from gripkit.control.mpc.controller import TactileMPC
from gripkit.drivers.base import GripperLimits, ObjectState, Rig, SafeState
from gripkit.errors import DataError, DeviceError, GripperFault, Interrupted, LimitError, SensorError, UsageError
from gripkit.rig.assembly import ground_truth_of

OBJECT = "wood_block"  # 40 mm wide and rigid: contact is unambiguous, a grasp settles within ~2 s
START_MM = 42.0
HOLD_S = 1.0
NO_APPROACH = {"approach_speed_mm_s": 0.0}
"""For the tests of the controller's ticks that count them from the first: the approach is tested on its own."""




def read_log(path: Path) -> list[dict[str, Any]]:
    """Every line must be one JSON object (json.loads refuses NaN-free-less junk and partial lines)."""
    lines = path.read_text().splitlines()
    assert lines, "the log is empty"
    return [json.loads(line, parse_constant=_refuse) for line in lines]


def _refuse(name: str) -> None:
    raise AssertionError(f"the log holds {name}, which is not JSON")


def ticks_of(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in records if r["type"] == "tick"]


def controller_ticks(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in ticks_of(records) if r["phase"] != "approach"]


def approach_ticks(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in ticks_of(records) if r["phase"] == "approach"]


def events(records: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [r for r in records if r["type"] == "event" and r["event"] == name]


def assert_commands_inside_limits(rig: Rig, records: list[dict[str, Any]]) -> None:
    """Every command inside the limits and within one period's travel at the speed limit of the opening the
    gripper reported the tick before (approach ticks: their own period); the gripper's own echo of the request
    inside the limits too. A gripper stopped at first contact in the approach is sent no command."""
    header = records[0]
    before = header["start_openings_mm"]
    for record in ticks_of(records):
        approaching = record["phase"] == "approach"
        period = 1.0 / header["approach_rate_hz"] if approaching else header["period_s"]
        for i, gripper in enumerate(rig.grippers):
            lim = gripper.limits
            command = record["commands_mm"][i]
            if command is None:
                assert approaching and record["contact"][i] and record["speeds_mm_s"][i] is None, record["tick"]
                continue
            assert lim.min_opening_mm <= command <= lim.max_opening_mm, (record["tick"], i, command)
            assert abs(command - before[i]) <= lim.max_speed_mm_s * period + 1e-9, (record["tick"], i)
            assert 0 < record["speeds_mm_s"][i] <= lim.max_speed_mm_s
            echo = record["status"][i]["requested_opening_mm"]
            assert lim.min_opening_mm - 0.4 <= echo <= lim.max_opening_mm + 0.4  # one count of rounding
        before = [s["opening_mm"] for s in record["status"]]


def assert_stopped_by_error(records: list[dict[str, Any]], error: Exception) -> None:
    assert records[-1]["type"] == "error"
    assert records[-1]["message"] == str(error)
    assert "\n" not in str(error)


def assert_safe_state(rig: Rig, agents: Sequence[int] = (1, 2)) -> None:
    """The grippers were told to go safe: open ones reach their maximum opening; held ones either keep their
    grip on the object (the command is left alone) or were stopped (rGTO cleared), and stay where they are."""
    rig.clock.sleep(5.0)  # the safe opening runs at the rig's safe speed
    for agent in agents:
        gripper = rig.grippers[agent - 1]
        if rig.safe_state is SafeState.OPEN:
            assert gripper.status().opening_mm == pytest.approx(gripper.limits.max_opening_mm, abs=0.5), agent
            continue
        model = rig.simulation.emulators[agent - 1].model
        before = gripper.status()
        assert before.object is ObjectState.CONTACT_CLOSING or model.command().rGTO == 0, agent
        rig.clock.sleep(1.0)
        assert gripper.status().opening_mm == pytest.approx(before.opening_mm, abs=0.4), agent


class Scripted:
    """A controller following a script of target openings per tick (test controllers, not mocks)."""

    name = "scripted"
    last_plan_mm = None

    def __init__(self, script: Callable[[int, np.ndarray], Sequence[float]], dt: float = 0.1) -> None:
        self.script = script
        self.dt = dt
        self.calls = 0

    def step(self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray) -> np.ndarray:
        assert len(frames) == 2 and all(f.shape == (240, 320, 3) for f in frames)
        targets = np.asarray(self.script(self.calls, openings_mm), dtype=float)
        self.calls += 1
        return targets


def learned(kind: ControllerKind, rig: Rig) -> LearnedMPCController:
    """The learned controller of a `weights init` bundle, bounded by the rig's limits (as run-controller builds it)."""
    return make_controller(ControllerKind(kind), weights=init_weights(kind), limits=[g.limits for g in rig.grippers])


def on_tick_at(tick: int, action: Callable[[], None]) -> Callable[[TickRecord], None]:
    def hook(record: TickRecord) -> None:
        if record.tick == tick:
            action()

    return hook


# --------------------------------------------------------------------------- every controller
@pytest.mark.parametrize("kind", list(ControllerKind))
def test_each_controller_runs_logs_every_tick_and_stays_inside_limits(
    kind: ControllerKind, make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig()
    limits = [g.limits for g in rig.grippers]
    if kind.learned:
        controller: Any = learned(kind, rig)
        rate = 10.0
    else:
        rate = 25.0
        controller = lambda refs: make_controller(kind, references=refs, limits=limits, dt_s=1 / rate)  # noqa: E731
    log = tmp_path / "run.jsonl"
    seen: list[TickRecord] = []
    result = run_closed_loop(
        rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=2.0), log=log,
        on_tick=seen.append, log_meta={"test": kind}, ground_truth=ground_truth_of(rig),
    )
    records = read_log(log)
    header = records[0]
    assert header["type"] == "start" and header["controller"] == kind and header["test"] == kind
    assert header["rate_hz"] == pytest.approx(rate) and header["start_width_mm"] == [START_MM, START_MM]
    assert records[-1]["type"] == "end" and records[-1]["result"] == json.loads(json.dumps(result.to_json()))

    # the approach to first contact, then every controller tick logged, in order, on the rate's grid, with
    # every field the brief lists; tick indices run on over both phases
    approach = approach_ticks(records)
    ticks = controller_ticks(records)
    assert approach and result.approach is not None and result.approach.ticks == len(approach)
    assert [t["tick"] for t in ticks_of(records)] == list(range(len(approach) + result.ticks)) == [r.tick for r in seen]
    assert ticks[0]["openings_mm"] == pytest.approx(result.approach.contact_openings_mm)
    assert ticks[0]["velocities_mm_s"] == [0.0, 0.0]
    t0 = ticks[0]["planned_s"]
    for t in ticks:
        assert t["planned_s"] == pytest.approx(t0 + (t["tick"] - len(approach)) / rate)
        assert t["start_s"] >= t["planned_s"] - 1e-9
        parts = t["latency_ms"]
        assert all(parts[p] >= 0 for p in ("read", "encode", "plan", "command", "monitor"))
        assert parts["total"] == pytest.approx(sum(parts[p] for p in ("read", "encode", "plan", "command", "monitor")))
        assert parts["control"] == pytest.approx(parts["encode"] + parts["plan"] + parts["command"])
        assert [f["serial"] for f in t["frames"]] == [s.serial for s in rig.sensors]
        assert all(f["timestamp_s"] <= t["start_s"] + 1e-9 for f in t["frames"])
        assert all(s["object"] in {o.value for o in ObjectState} and s["fault"] == 0 for s in t["status"])
        assert all("current_ma" in s for s in t["status"])
        assert len(t["openings_mm"]) == len(t["velocities_mm_s"]) == len(t["targets_mm"]) == 2
        if kind == "pd":
            assert t["plan_mm"] is None
        else:
            assert np.shape(t["plan_mm"]) == (2, 15)
        assert t["truth"] is not None and len(t["truth"]["agents"]) == 2
    counters = np.array([[f["counter"] for f in t["frames"]] for t in ticks])
    assert (np.diff(counters, axis=0) >= 0).all()
    # the controller is fed back the opening it asked for last tick (inside the limits and one period's travel),
    # which was sent as a whole count within half a count and the hysteresis, and that opening's velocity
    from gripkit.control.loop.grasp import HYSTERESIS_COUNTS

    counts_mm = np.array([g.opening_step_mm for g in rig.grippers])
    for earlier, later in zip(ticks, ticks[1:], strict=False):
        fed, sent = np.array(later["openings_mm"]), np.array(earlier["commands_mm"])
        assert np.all(np.abs(fed - sent) <= (0.5 + HYSTERESIS_COUNTS) * counts_mm + 1e-9), (fed, sent)
        step = (fed - np.array(earlier["openings_mm"])) * rate
        assert later["velocities_mm_s"] == pytest.approx(step.tolist())
    assert_commands_inside_limits(rig, records)

    # the report
    assert result.controller == kind and result.rate_hz == pytest.approx(rate)
    assert result.missed_ticks == 0 and result.achieved_rate_hz == pytest.approx(rate)
    assert result.final_openings_mm == pytest.approx([s["opening_mm"] for s in ticks[-1]["status"]])
    for part, stats in result.latency.items():
        assert 0 <= stats.median_ms <= stats.p99_ms, part
    assert result.latency["encode"].median_ms > 0, "the frames -> features stage was timed"
    assert result.ground_truth is not None and result.ground_truth.object_name == OBJECT
    assert result.log_path == str(log)
    json.dumps(result.to_json(), allow_nan=False)
    if kind in ("two-agent", "single"):
        assert result.stable_grasp and result.success and result.outcome == "held", result.outcome
        assert 0 < result.time_to_stable_grasp_s < 2.0
        assert result.held_s >= HOLD_S - 1e-6
        assert result.opening_difference_mm is not None and result.opening_difference_mm < 5.0
        stable = next(r for r in records if r.get("event") == "stable_grasp")
        hold = [t for t in ticks if t["phase"] == "hold"]
        assert hold and hold[0]["tick"] == stable["tick"] + 1
        window_ticks = round(GraspCriteria().steady_window_s * rate)
        for agent in (0, 1):
            gaps = "".join("x" if t["contact"][agent] else "-" for t in hold).split("x")
            assert max(map(len, gaps)) < window_ticks, "held: never out of contact for a whole window"
        assert max(result.ground_truth.slip_during_hold_mm) < GraspCriteria().no_slip_mm
    else:
        assert result.stable_grasp or result.outcome.startswith("no stable grasp within 2 s")


def test_single_agent_weights_drive_each_gripper_with_their_own_plan(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig()
    controller = learned("single", rig)
    log = tmp_path / "single.jsonl"
    run_closed_loop(
        rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=2.0), log=log,
    )
    ticks = controller_ticks(read_log(log))
    plans = np.array([t["plan_mm"] for t in ticks])
    assert plans.shape[1:] == (2, 15)
    assert not np.allclose(plans[:, 0], plans[:, 1]), "the two sensors differ, so do their one-agent plans"


# --------------------------------------------------------------------------- the clamp
def misbehaving_controller() -> LearnedMPCController:
    """Weights that believe a hair of motion fixes any contact error at almost no cost (tiny A_f, Q_v, Q_a; a
    huge contact weight), no bounds in the weights, the MPC left unbounded and the controller unclamped: the
    plan flies hundreds of mm outside the stroke, and only the loop stands between it and the grippers."""
    bundle = init_weights("two-agent")
    A_f = np.zeros_like(bundle.A_f)
    A_f[0] = 1e-4
    L_q = bundle.L_q.copy()
    L_q[0, 0] = 1e4
    wild = replace(
        bundle, A_f=A_f, C_f=-0.5 * A_f, L_q=L_q, L_qc=L_q, Q_v=1e-6, Q_a=1e-6,
        a_max=None, v_max=None, p_min=None, p_max=None,
    )
    return LearnedMPCController(
        TactileEncoder.from_bundle(wild), TactileMPC(wild), grippers=2, limits=None, bounded=False
    )


def test_misbehaving_weights_never_command_outside_limits(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    narrow = GripperLimits(min_opening_mm=20.0, max_opening_mm=60.0, max_speed_mm_s=30.0, max_force_pct=40.0)
    rig = make_rig(limits=narrow)
    log = tmp_path / "wild.jsonl"
    run_closed_loop(
        rig, misbehaving_controller(), LoopSettings(duration_s=HOLD_S, start_width_mm=50.0, grasp_timeout_s=2.0),
        log=log,
    )
    records = read_log(log)
    targets = np.array([t["targets_mm"] for t in controller_ticks(records)])
    assert (np.abs(targets - 40) > 200).any(), "the weights do ask for openings far outside the stroke"
    assert_commands_inside_limits(rig, records)
    commands = np.array([t["commands_mm"] for t in controller_ticks(records)])
    assert commands.min() >= 20.0 and commands.max() <= 60.0


def test_a_controller_jumping_between_extremes_moves_one_period_at_a_time(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig("empty")
    jumpy = Scripted(lambda k, p: [1e6, -1e6] if k % 4 < 2 else [-1e6, 1e6])
    log = tmp_path / "jumpy.jsonl"
    run_closed_loop(
        rig, jumpy, LoopSettings(duration_s=HOLD_S, start_width_mm=40.0, grasp_timeout_s=1.5, **NO_APPROACH), log=log,
    )
    records = read_log(log)
    assert_commands_inside_limits(rig, records)
    ticks = ticks_of(records)
    reach = rig.grippers[0].limits.max_speed_mm_s * 0.1
    count = rig.grippers[0].opening_step_mm  # one period's travel, sent as the nearest whole count
    assert abs(ticks[0]["commands_mm"][0] - (records[0]["start_openings_mm"][0] + reach)) <= count / 2 + 1e-9
    fastest, limit = max(max(t["speeds_mm_s"]) for t in ticks), rig.grippers[0].limits.max_speed_mm_s
    assert limit - count / 0.1 <= fastest <= limit  # at the limit, but for the count the travel is rounded to


def test_a_non_finite_target_stops_the_loop_in_the_safe_state(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    broken = Scripted(lambda k, p: [p[0] - 0.5, math.nan] if k == 3 else p - 0.5)
    log = tmp_path / "nan.jsonl"
    with pytest.raises(ControlLoopError, match=r"at tick 3 \(grasp\): agent 2 gripper: .*non-finite") as caught:
        run_closed_loop(rig, broken, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH), log=log)
    assert isinstance(caught.value.cause, LimitError) and caught.value.tick == 3
    records = read_log(log)
    assert_stopped_by_error(records, caught.value)
    assert len(ticks_of(records)) == 3, "nothing was commanded in the broken tick"
    assert_safe_state(rig)


# --------------------------------------------------------------------------- the watchdog
def test_a_gripper_that_goes_silent_mid_run(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    controller = learned("two-agent", rig)
    log = tmp_path / "silent.jsonl"
    hook = on_tick_at(5, rig.simulation.emulators[1].go_silent)
    with pytest.raises(ControlLoopError) as caught:
        run_closed_loop(
            rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH), log=log,
            on_tick=hook,
        )
    message = str(caught.value)
    assert "at tick 6" in message and "agent 2 gripper" in message and "failed after" in message
    assert "could not reach the safe state" in message, "the silent gripper cannot be told to stop"
    assert isinstance(caught.value.cause, DeviceError) and caught.value.exit_code == DeviceError.exit_code
    records = read_log(log)
    assert_stopped_by_error(records, caught.value)
    assert_safe_state(rig, agents=(1,))


def test_a_sensor_that_stalls_mid_run(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    controller = learned("two-agent", rig)
    log = tmp_path / "stall.jsonl"
    with pytest.raises(ControlLoopError, match=r"at tick 8 \(grasp\): sensor SIM1-0001: no frame") as caught:
        run_closed_loop(
            rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH), log=log,
            on_tick=on_tick_at(7, rig.simulation.sensors[0].stall),
        )
    assert isinstance(caught.value.cause, SensorError)
    assert "safe state" in str(caught.value) and "except" not in str(caught.value)
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig)


def test_a_gripper_fault_mid_run(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    controller = learned("single", rig)
    log = tmp_path / "fault.jsonl"
    with pytest.raises(ControlLoopError, match=r"at tick 5 .*agent 1 gripper.*0x0E \(overcurrent\)") as caught:
        run_closed_loop(
            rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH), log=log,
            on_tick=on_tick_at(4, lambda: rig.simulation.emulators[0].raise_fault(0x0E)),
        )
    assert isinstance(caught.value.cause, GripperFault) and caught.value.exit_code == GripperFault.exit_code
    assert "except: agent 1 gripper: could not reach the safe state" in str(caught.value)
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig, agents=(2,))


def test_ctrl_c_puts_the_grippers_in_the_safe_state(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    controller = learned("two-agent", rig)
    log = tmp_path / "ctrl_c.jsonl"

    def interrupt() -> None:
        raise KeyboardInterrupt

    with pytest.raises(Interrupted, match=r"at tick 12 .*Ctrl-C.*'open' safe state") as caught:
        run_closed_loop(
            rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH), log=log,
            on_tick=on_tick_at(12, interrupt),
        )
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig)


def test_a_tick_that_overruns_is_counted_and_a_long_overrun_trips_the_watchdog(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig()
    # the rig's clock moves on inside the tick, as a real clock does when a tick takes long
    late = Scripted(lambda k, p: p - 0.2)
    hook = on_tick_at(3, lambda: rig.clock.advance(0.15))  # 50 ms past the 100 ms period: within the margin
    result = run_closed_loop(
        rig, late, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=1.0, **NO_APPROACH),
        on_tick=hook,
    )
    assert result.missed_ticks == 1

    # 350 ms inside tick 3: it misses, and the loop skips slots 4 and 5 instead of bursting through them
    log = tmp_path / "behind.jsonl"
    late = Scripted(lambda k, p: p - 0.2)
    result = run_closed_loop(
        rig, late,
        LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=1.0, overrun_margin_s=math.inf,
                     **NO_APPROACH),
        log=log, on_tick=on_tick_at(3, lambda: rig.clock.advance(0.35)),
    )
    indices = [t["tick"] for t in ticks_of(read_log(log))]
    assert indices[:5] == [0, 1, 2, 3, 6] and late.calls == result.ticks == len(indices)
    assert result.missed_ticks == 3

    log = tmp_path / "overrun.jsonl"
    late = Scripted(lambda k, p: p - 0.2)
    with pytest.raises(ControlLoopError, match=r"at tick 3 .*overran its 100 ms period by 150\.0 ms") as caught:
        run_closed_loop(
            rig, late, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, overrun_margin_s=0.1, **NO_APPROACH),
            log=log, on_tick=on_tick_at(3, lambda: rig.clock.advance(0.25)),
        )
    assert caught.value.cause is not None
    assert_stopped_by_error(read_log(log), caught.value)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full to stand in for a full disk")
def test_a_log_that_cannot_be_written_stops_the_loop_safely(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    with pytest.raises(ControlLoopError, match="cannot write the control log /dev/full: No space left") as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM), log="/dev/full",
        )
    assert isinstance(caught.value.cause, DataError)
    assert_safe_state(rig)


# --------------------------------------------------------------------------- outcomes
def test_a_lost_grasp_is_reported_with_the_drop(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    # close onto the 40 mm block, hold, then let go after 2.5 s: the loop sees the grasp lost, the world a drop
    letting_go = Scripted(lambda k, p: [45.0, 45.0] if k >= 25 else [38.5, 38.5])
    result = run_closed_loop(
        rig, letting_go, LoopSettings(duration_s=5.0, start_width_mm=START_MM, grasp_timeout_s=2.0),
        ground_truth=ground_truth_of(rig),
    )
    assert result.stable_grasp and not result.success
    assert result.outcome.startswith("grasp lost: agent") and "dropped (ground truth)" in result.outcome
    assert 0 < result.held_s < 5.0


def test_the_simulated_rig_hands_the_loop_its_world_as_typed_truth(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    read = ground_truth_of(rig)
    assert read is not None
    for gripper in rig.grippers:  # onto the block, so the forces are not all zero
        gripper.move_and_wait(38.0, speed_mm_s=50.0)
    truth, state = read(), rig.simulation.world.state()
    assert isinstance(truth, WorldTruth) and truth.object_name == OBJECT == state.object_name
    assert [a.normal_force_n for a in truth.agents] == [c.normal_force_n for c in state.agents]
    assert all(a.in_contact and a.normal_force_n > 0 for a in truth.agents)
    assert (truth.held, truth.dropped, truth.damaged) == (state.held, state.dropped, state.damaged)
    logged = truth.to_json()
    assert set(logged) == {"held", "dropped", "damaged", "agents"}
    assert set(logged["agents"][1]) == {"in_contact", "normal_force_n", "slipping", "slip_mm", "damaged"}


def test_on_hardware_slip_and_damage_are_reported_unobservable(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()  # given no ground truth, as on a real rig
    controller = learned("two-agent", rig)
    result = run_closed_loop(
        rig, controller, LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=2.0),
    )
    assert result.success and result.ground_truth is None
    report = result.to_json()
    assert report["slip_observable"] is False and "not observable on hardware" in report["ground_truth"]


def test_bad_requests_are_refused_before_anything_moves(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    controller = learned("two-agent", rig)
    opening = rig.grippers[0].status().opening_mm
    with pytest.raises(LimitError, match="agent 1 gripper: start width 90 mm is outside its limits 2..85 mm"):
        run_closed_loop(rig, controller, LoopSettings(start_width_mm=90.0))
    with pytest.raises(LimitError, match="force 80 % is outside its limit"):
        run_closed_loop(rig, controller, LoopSettings(force_pct=80.0))
    with pytest.raises(UsageError, match="loop setting duration_s must be a number > 0"):
        run_closed_loop(rig, controller, LoopSettings(duration_s=0.0))
    with pytest.raises(UsageError, match="control log"):
        run_closed_loop(rig, controller, LoopSettings(), log=tmp_path / "no" / "such" / "dir.jsonl")
    with pytest.raises(UsageError, match="made for 10 Hz .* not 25 Hz"):
        run_closed_loop(rig, controller, LoopSettings(rate_hz=25.0, start_width_mm=START_MM))
    for speed in (-1.0, math.nan, math.inf):
        with pytest.raises(UsageError, match="loop setting approach_speed_mm_s must be a number >= 0 mm/s"):
            run_closed_loop(rig, controller, LoopSettings(approach_speed_mm_s=speed, start_width_mm=START_MM))
    assert rig.grippers[0].status().opening_mm == opening


def test_a_start_width_that_squeezes_the_object_is_refused(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    controller = learned("two-agent", rig)
    with pytest.raises(ControlLoopError, match="before the first tick .*touches something at the start width 30 mm"):
        run_closed_loop(rig, controller, LoopSettings(start_width_mm=30.0))


# --------------------------------------------------------------------------- contact
def test_tactile_contact_grows_with_the_press_and_is_nothing_in_free_air(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    for gripper in rig.grippers:
        gripper.move_and_wait(45.0, speed_mm_s=50.0)
    references = [s.capture_reference(5) for s in rig.sensors]
    contact = TactileContact(references)
    free = [s.read_latest().image for s in rig.sensors]
    assert [contact.area_px(i, f) for i, f in enumerate(free)] == [0, 0]
    areas = []
    for opening in (39.3, 38.5):  # just inside the 40 mm block, then harder
        for gripper in rig.grippers:
            gripper.move_and_wait(opening, speed_mm_s=20.0)
        rig.clock.sleep(0.2)
        areas.append([contact.area_px(i, s.read_latest().image) for i, s in enumerate(rig.sensors)])
    light, hard = areas
    assert all(a >= GraspCriteria().approach_contact_px for a in light), light
    assert all(h > max(a, GraspCriteria().contact_min_px) for a, h in zip(light, hard, strict=True)), areas


# --------------------------------------------------------------------------- the approach
def test_the_approach_closes_to_first_contact_and_hands_over(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    log = tmp_path / "approach.jsonl"
    result = run_closed_loop(
        rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, grasp_timeout_s=2.0), log=log,
        ground_truth=ground_truth_of(rig),
    )
    records = read_log(log)
    header, approach = records[0], approach_ticks(records)
    assert header["start_width_mm"] == [85.0, 85.0] and header["approach_speed_mm_s"] == 20.0
    assert header["approach_rate_hz"] == 25.0
    assert_commands_inside_limits(rig, records)

    # 25 Hz ticks on their own grid, both grippers closing 0.8 mm a tick at 20 mm/s until each touches
    t0 = approach[0]["planned_s"]
    for t in approach:
        assert t["planned_s"] == pytest.approx(t0 + t["tick"] * 0.04)
        assert t["plan_mm"] is None and t["latency_ms"]["encode"] == 0.0
        for i in (0, 1):
            if t["commands_mm"][i] is not None:
                assert t["speeds_mm_s"][i] == 20.0 and t["velocities_mm_s"][i] == -20.0
    first = [t["commands_mm"] for t in approach[:3]]
    assert np.diff(np.array(first), axis=0) == pytest.approx(np.full((2, 2), -0.8))
    touches = events(records, "first_contact")
    assert sorted(e["agent"] for e in touches) == [1, 2]
    for event in touches:
        assert event["by"] == "tactile" and event["contact_px"] >= GraspCriteria().approach_contact_px
        assert 38.5 < event["opening_mm"] < 40.0  # just inside the 40 mm block
        later = [t for t in approach if t["tick"] > event["tick"]]
        assert all(t["commands_mm"][event["agent"] - 1] is None for t in later), "stopped where it touched"
    last = approach[-1]
    assert all(a["in_contact"] and a["normal_force_n"] < 20.0 for a in last["truth"]["agents"]), "a light touch"

    # the report: the approach apart, the controller's time to stable grasp from the hand-over
    report = result.approach
    assert report is not None and report.reached_contact and report.ticks == len(approach)
    assert report.speed_mm_s == (20.0, 20.0) and report.rate_hz == 25.0 and report.missed_ticks == 0
    assert report.contact_by == ("tactile", "tactile")
    assert report.contact_openings_mm == pytest.approx([s["opening_mm"] for s in last["status"]])
    travel_s = (85.0 - 40.0) / 20.0
    assert travel_s < report.duration_s < travel_s + 0.2
    assert events(records, "approach_done")[0]["duration_s"] == pytest.approx(report.duration_s)
    handover = controller_ticks(records)[0]
    assert handover["tick"] == last["tick"] + 1 and handover["phase"] == "grasp"
    assert handover["planned_s"] == pytest.approx(t0 + report.duration_s)
    assert handover["openings_mm"] == pytest.approx(report.contact_openings_mm)
    assert result.success and result.outcome == "held", result.outcome
    assert 0 < result.time_to_stable_grasp_s < 2.0 and result.ticks == len(controller_ticks(records))


def test_a_gripper_stopped_by_its_own_contact_detection(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    """With the tactile threshold out of reach, only gOBJ can end the approach: the fingers stall on the block
    at the force limit (20 N at 0 %) and the gripper reports contact."""
    rig = make_rig()
    blind = GraspCriteria(approach_contact_px=10**9)
    log = tmp_path / "gobj.jsonl"
    result = run_closed_loop(
        rig, Scripted(lambda k, p: p),
        LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, grasp_timeout_s=1.0, force_pct=0.0, criteria=blind),
        log=log,
    )
    assert result.approach is not None and result.approach.contact_by == ("gOBJ", "gOBJ")
    records = read_log(log)
    for event in events(records, "first_contact"):
        status = approach_ticks(records)[-1]["status"][event["agent"] - 1]
        assert status["object"] == ObjectState.CONTACT_CLOSING.value
    assert_commands_inside_limits(rig, records)


def test_an_approach_that_touches_nothing_ends_at_the_safe_minimum(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig("empty")
    log = tmp_path / "nothing.jsonl"
    result = run_closed_loop(
        rig, lambda refs: make_controller(ControllerKind.PD, references=refs, dt_s=0.04),
        LoopSettings(duration_s=HOLD_S, start_width_mm=12.0), log=log,
    )
    assert not result.success and not result.stable_grasp and result.ticks == 0
    both = "agent 1 gripper and agent 2 gripper"
    assert result.outcome == f"approach: {both} reached the safe minimum 2 mm without touching"
    report = result.approach
    assert report is not None and not report.reached_contact and report.contact_openings_mm == (None, None)
    assert (12.0 - 2.0) / 20.0 < report.duration_s < (12.0 - 2.0) / 20.0 + 0.2
    records = read_log(log)
    assert_commands_inside_limits(rig, records)
    assert not controller_ticks(records) and events(records, "approach_failed")[0]["outcome"] == result.outcome
    assert records[-1]["type"] == "end"
    commands = [c for t in approach_ticks(records) for c in t["commands_mm"]]
    assert min(commands) == 2.0, "down to the safe minimum, never past it"
    for gripper in rig.grippers:
        assert gripper.status().opening_mm == pytest.approx(2.0, abs=0.4)


def test_an_approach_that_runs_out_of_time(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig("empty")
    log = tmp_path / "late.jsonl"
    # the clock jumps 5 s inside tick 2: the fingers, only ever commanded two ticks ahead, are still far open
    result = run_closed_loop(
        rig, Scripted(lambda k, p: p), LoopSettings(duration_s=HOLD_S, start_width_mm=60.0, overrun_margin_s=math.inf),
        log=log, on_tick=on_tick_at(2, lambda: rig.clock.advance(5.0)),
    )
    timeout_s = (60.0 - 2.0) / 20.0 + 2.0
    assert result.outcome.startswith(f"approach: no first contact within {timeout_s:.3g} s (agent 1 gripper at 5")
    assert result.approach is not None and result.approach.ticks == 3 and result.approach.missed_ticks == 1
    assert not result.success and result.ticks == 0
    assert_commands_inside_limits(rig, read_log(log))


def test_approach_speeds_are_kept_inside_the_limits(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    narrow = GripperLimits(min_opening_mm=20.0, max_opening_mm=60.0, max_speed_mm_s=30.0, max_force_pct=40.0)
    rig = make_rig(limits=narrow)
    for asked, ran in ((1000.0, 30.0), (5.0, 20.0)):  # at most the limit, at least the 2F-85's slowest
        log = tmp_path / f"speed-{asked:g}.jsonl"
        result = run_closed_loop(
            rig, Scripted(lambda k, p: p),
            LoopSettings(duration_s=HOLD_S, start_width_mm=50.0, grasp_timeout_s=1.0, approach_speed_mm_s=asked),
            log=log,
        )
        assert result.approach is not None and result.approach.speed_mm_s == (ran, ran)
        records = read_log(log)
        assert_commands_inside_limits(rig, records)
        sent = [v for t in approach_ticks(records) for v in t["speeds_mm_s"] if v is not None]
        assert sent and set(sent) == {ran}


def test_ctrl_c_during_the_approach_ends_in_the_safe_state(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig(safe_state=SafeState.OPEN)
    log = tmp_path / "ctrl_c.jsonl"

    def interrupt() -> None:
        raise KeyboardInterrupt

    with pytest.raises(Interrupted, match=r"at tick 5 \(approach\): stopped by the user \(Ctrl-C\).*'open'") as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S), log=log, on_tick=on_tick_at(5, interrupt),
        )
    records = read_log(log)
    assert_stopped_by_error(records, caught.value)
    assert records[-1]["phase"] == "approach" and not controller_ticks(records)
    assert_safe_state(rig)


def test_a_gripper_that_goes_silent_during_the_approach(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    log = tmp_path / "silent.jsonl"
    silent = r"at tick 4 \(approach\): gripper 'agent 2 gripper'.*failed after"
    with pytest.raises(ControlLoopError, match=silent) as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S), log=log,
            on_tick=on_tick_at(3, rig.simulation.emulators[1].go_silent),
        )
    assert isinstance(caught.value.cause, DeviceError)
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig, agents=(1,))


def test_a_bug_mid_run_is_logged_and_leaves_as_itself(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    """A bug is no fault to word, but the tick log still ends saying where and why the run stopped."""
    rig = make_rig(safe_state=SafeState.OPEN)
    log = tmp_path / "bug.jsonl"

    def bug() -> None:
        raise ZeroDivisionError("division by zero")

    with pytest.raises(ZeroDivisionError):
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH),
            log=log, on_tick=on_tick_at(6, bug),
        )
    last = read_log(log)[-1]
    assert last["type"] == "error" and last["tick"] == 6
    assert "at tick 6" in last["message"] and "ZeroDivisionError: division by zero" in last["message"]
    assert "'open' safe state" in last["message"]
    assert_safe_state(rig)
