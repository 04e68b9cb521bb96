"""Both grippers commanded at once: the two-call runner on its own, then the loop on the simulated rig with a
fault in one (or both) of the two parallel commands; either way both grippers end in the rig's safe state and
the run ends in one line."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from gripkit.control.loop import ControlLoopError, LoopSettings, run_closed_loop
from gripkit.control.loop.pair import BothGrippers
from gripkit.drivers.base import Rig, SafeState
from gripkit.errors import DeviceError, GripperFault
from tests.test_loop import (
    HOLD_S,
    NO_APPROACH,
    START_MM,
    assert_safe_state,
    assert_stopped_by_error,
    learned,
    on_tick_at,
    read_log,
    ticks_of,
)


# ------------------------------------------------------------------------------ the two-call runner
def test_the_two_calls_run_at_the_same_time() -> None:
    meet = threading.Barrier(2, timeout=10.0)  # broken (an error) unless both calls are in it together
    threads: dict[str, str] = {}

    def call(name: str) -> Callable[[], str]:
        def run() -> str:
            threads[name] = threading.current_thread().name
            meet.wait()
            return name

        return run

    with BothGrippers() as both:
        assert both.run([call("agent 1"), call("agent 2")]) == ["agent 1", "agent 2"]
        assert both.run([call("again 1"), call("again 2")]) == ["again 1", "again 2"]
    assert threads["agent 1"] == threads["again 1"] == threading.current_thread().name  # on the loop's thread
    assert threads["agent 2"] == threads["again 2"] != threads["agent 1"]  # on the one long-lived worker


def test_a_failure_is_raised_once_the_other_command_has_returned() -> None:
    started, finished = threading.Event(), threading.Event()

    def failing() -> None:
        started.wait(10.0)
        raise GripperFault("agent 1 gripper: fault 0x0E (overcurrent)", 0x0E)

    def slow() -> str:
        started.set()
        threading.Event().wait(0.05)
        finished.set()
        return "sent"

    with BothGrippers() as both, pytest.raises(GripperFault, match="agent 1 gripper") as raised:
        both.run([failing, slow])
    assert finished.is_set(), "the error came while agent 2's exchange was still on its link"
    assert raised.value.code == 0x0E and "same time" not in str(raised.value)


def test_when_both_fail_the_line_names_both_and_keeps_the_first_exit_code() -> None:
    def fault() -> None:
        raise GripperFault("agent 1 gripper: fault 0x0E (overcurrent)", 0x0E)

    def silent() -> None:
        raise DeviceError("agent 2 gripper: a move failed after 3 attempts\n(no reply)")

    with BothGrippers() as both, pytest.raises(GripperFault) as raised:
        both.run([fault, silent])
    message = str(raised.value)
    assert message == (
        "agent 1 gripper: fault 0x0E (overcurrent); at the same time agent 2 gripper: a move failed after 3 attempts "
        "(no reply)"
    )
    assert raised.value.exit_code == GripperFault.exit_code


def test_in_series_agent_2_is_not_commanded_after_agent_1_failed() -> None:
    called: list[int] = []

    def fault() -> None:
        called.append(1)
        raise GripperFault("agent 1 gripper: fault", 0x0E)

    with pytest.raises(GripperFault):
        BothGrippers(parallel=False).run([fault, lambda: called.append(2)])
    assert called == [1]


# ---------------------------------------------------------------------------------------- the loop
def test_parallel_and_serial_commands_run_the_same_grasp(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    """On the simulated clock the two exchanges of a tick happen at the same instant either way, so the runs
    must agree command for command: sending at once changes when, not what."""
    runs = []
    for parallel in (True, False):
        rig = make_rig()
        log = tmp_path / f"parallel_{parallel}.jsonl"
        result = run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM), log=log,
            parallel_commands=parallel,
        )
        runs.append((result.outcome, [t["commands_mm"] for t in ticks_of(read_log(log))]))
    assert runs[0] == runs[1]
    assert len(runs[0][1]) > 10


@pytest.mark.parametrize("safe_state", [SafeState.HOLD, SafeState.OPEN])
def test_a_fault_in_one_parallel_command_puts_both_grippers_in_the_safe_state(
    safe_state: SafeState, make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    rig = make_rig(safe_state=safe_state)
    log = tmp_path / "fault.jsonl"
    with pytest.raises(ControlLoopError, match=r"at tick 5 \(grasp\): .*agent 2 gripper.*0x0C") as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH),
            log=log, on_tick=on_tick_at(4, lambda: rig.simulation.emulators[1].raise_fault(0x0C)),
        )
    assert isinstance(caught.value.cause, GripperFault) and caught.value.exit_code == GripperFault.exit_code
    assert_stopped_by_error(read_log(log), caught.value)
    if safe_state is SafeState.HOLD:  # stop() needs no motion, so the faulted gripper is stopped too
        assert "except" not in str(caught.value)
        assert_safe_state(rig)
    else:  # a faulted gripper cannot open: the line says so, the other one opens
        assert "except: agent 2 gripper: could not reach the safe state" in str(caught.value)
        assert_safe_state(rig, agents=(1,))


def test_both_parallel_commands_failing_is_one_line_naming_both(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    log = tmp_path / "both.jsonl"

    def both_fail() -> None:
        rig.simulation.emulators[0].raise_fault(0x0E)
        rig.simulation.emulators[1].raise_fault(0x0A)

    with pytest.raises(ControlLoopError) as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=START_MM, **NO_APPROACH),
            log=log, on_tick=on_tick_at(3, both_fail),
        )
    message = str(caught.value)
    assert "at tick 4" in message and "\n" not in message
    assert "agent 1 gripper" in message and "0x0E" in message
    assert "at the same time" in message and "agent 2 gripper" in message and "0x0A" in message
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig)


def test_a_gripper_going_silent_during_the_parallel_approach(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    log = tmp_path / "approach.jsonl"
    with pytest.raises(ControlLoopError, match=r"\(approach\): .*agent 1 gripper.*failed after") as caught:
        run_closed_loop(
            rig, learned("two-agent", rig), LoopSettings(duration_s=HOLD_S, start_width_mm=60.0), log=log,
            on_tick=on_tick_at(2, rig.simulation.emulators[0].go_silent),
        )
    assert isinstance(caught.value.cause, DeviceError)
    assert "except: agent 1 gripper: could not reach the safe state" in str(caught.value)
    assert_stopped_by_error(read_log(log), caught.value)
    assert_safe_state(rig, agents=(2,))
