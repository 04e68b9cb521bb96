"""The guarded activity: whatever ends it early, the grippers are sent to the safe state and one line says so."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from gripkit.drivers.base import SafeState
from gripkit.errors import DeviceError, GripperFault, Interrupted, SensorError
from gripkit.guard import ActivityInterrupted, ActivityStopped, guarded
from gripkit.rig.assembly import open_rig
from gripkit.sim.rig import build_sim_rig


@pytest.fixture
def rig() -> Iterator:
    rig = build_sim_rig("empty", safe_state=SafeState.OPEN)
    try:
        for gripper in rig.grippers:
            gripper.move_and_wait(30.0, speed_mm_s=150.0)
        yield rig
    finally:
        rig.close()


def sent_safe(rig) -> bool:
    """Both grippers asked to open fully: the 'open' safe state."""
    return all(g.status().requested_opening_mm == pytest.approx(g.limits.max_opening_mm, abs=0.5) for g in rig.grippers)


def test_a_fault_sends_both_grippers_safe_and_is_one_line_keeping_its_exit_code(rig) -> None:
    recorded: list[str] = []
    with pytest.raises(ActivityStopped) as caught:
        with guarded(rig, "rehearsal", where=lambda: "at step 3", on_stop=recorded.append, note="data kept"):
            raise SensorError("sensor SIM2-0002: no frame within 1 s")
    line = str(caught.value)
    assert line == ("rehearsal at step 3: sensor SIM2-0002: no frame within 1 s; grippers put in the 'open' safe "
                    "state; data kept")
    assert recorded == [line] and caught.value.exit_code == SensorError.exit_code
    assert isinstance(caught.value.cause, SensorError) and sent_safe(rig)


@pytest.mark.parametrize("failure", [SensorError("sensor SIM2-0002: no frame within 1 s"), ValueError("a bug")])
def test_a_rig_in_a_with_block_is_made_safe_by_the_guard_then_closed_however_the_block_ends(failure) -> None:
    """`with open_rig(...) as rig:` replaces open/try/finally/close: the guard's safe state first, then every
    device released (a fault and a bug alike)."""
    safe: list[bool] = []
    with pytest.raises((ActivityStopped, ValueError)):
        with open_rig(sim=True, sim_object="empty", safe_state=SafeState.OPEN) as rig:
            try:
                with guarded(rig, "rehearsal"):
                    raise failure
            finally:
                safe.append(sent_safe(rig))
    assert safe == [True]
    for sensor in rig.sensors:
        with pytest.raises(SensorError, match="not started"):
            sensor.read_latest(0.1)
    for gripper in rig.grippers:  # the emulators it talked to are stopped too
        with pytest.raises(DeviceError):
            gripper.status()


def test_ctrl_c_is_an_interruption_with_exit_130(rig) -> None:
    with pytest.raises(ActivityInterrupted) as caught:
        with guarded(rig, "rehearsal"):
            raise KeyboardInterrupt
    assert isinstance(caught.value, Interrupted) and caught.value.exit_code == 130
    assert str(caught.value).startswith("rehearsal: stopped by the user (Ctrl-C); grippers put in the 'open'")
    assert sent_safe(rig)


@pytest.mark.parametrize(("signum", "cause"), [(signal.SIGTERM, "stopped by SIGTERM"),
                                               (signal.SIGHUP, "stopped by SIGHUP (the terminal closed)")])
def test_sigterm_and_sighup_stop_the_block_as_ctrl_c_does_and_are_named(rig, signum, cause) -> None:
    with pytest.raises(ActivityInterrupted) as caught:
        with guarded(rig, "rehearsal"):
            os.kill(os.getpid(), signum)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
    assert str(caught.value).startswith(f"rehearsal: {cause}; grippers put in the 'open' safe state")
    assert "Ctrl-C" not in str(caught.value) and caught.value.exit_code == 130
    assert sent_safe(rig)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # and the handler is given back


def test_a_stop_error_raised_inside_is_a_cause_like_any_other(rig) -> None:
    """The loop's watchdog raises its own ActivityStopped subclass from inside: it still stops the grippers."""
    with pytest.raises(ActivityStopped) as caught:
        with guarded(rig, "loop"):
            raise ActivityStopped("the tick overran its period")
    assert str(caught.value).startswith("loop: the tick overran its period; grippers put in")
    assert sent_safe(rig)


def test_an_inner_guard_s_error_passes_the_outer_one_unchanged(rig) -> None:
    outer_stops: list[str] = []
    with pytest.raises(ActivityStopped) as caught:
        with guarded(rig, "outer", on_stop=outer_stops.append), guarded(rig, "inner"):
            raise GripperFault("agent 1 gripper: overcurrent", 0x0E)
    assert str(caught.value).startswith("inner: agent 1 gripper: overcurrent")
    assert outer_stops == [] and caught.value.exit_code == GripperFault.exit_code


def test_a_bug_leaves_as_itself_after_the_safe_state(rig) -> None:
    with pytest.raises(ZeroDivisionError):
        with guarded(rig, "rehearsal"):
            _ = 1 / 0
    assert sent_safe(rig)


def test_safe_at_end_also_after_a_normal_end(rig) -> None:
    with guarded(rig, "rehearsal"):
        pass
    assert not sent_safe(rig)
    with guarded(rig, "rehearsal", safe_at_end=True):
        pass
    assert sent_safe(rig)


def test_an_activity_runs_in_a_worker_thread(rig) -> None:
    """Collection, the loop and replay are library calls too (a notebook may run one in a thread): there no stop
    signal can arrive, so the guard installs no handler rather than failing before the activity starts."""
    import threading

    outcome: list[BaseException | str] = []

    def activity() -> None:
        try:
            with guarded(rig, "rehearsal", safe_at_end=True):
                rig.grippers[0].status()
            outcome.append("ran")
        except BaseException as exc:  # noqa: BLE001 - reported to the test's thread
            outcome.append(exc)

    worker = threading.Thread(target=activity)
    worker.start()
    worker.join(30.0)
    assert outcome == ["ran"] and sent_safe(rig)
    with pytest.raises(ActivityStopped, match="rehearsal: agent 1 gripper: overcurrent"):
        with guarded(rig, "rehearsal"):  # and the main thread's guard still works after it
            raise GripperFault("agent 1 gripper: overcurrent", 0x0E)
