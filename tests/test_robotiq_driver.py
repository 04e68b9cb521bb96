"""The Robotiq driver against the emulated gripper, over a real pseudo-terminal and over loopback TCP.

Nothing here is mocked: the driver speaks Modbus RTU through pymodbus to the emulator's pymodbus slave,
whose registers come from the gripper model. The model records the command blocks it receives so the
tests can check what actually reached the "gripper".
"""

from __future__ import annotations

import os
import pty
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest
import serial

from gripkit.clock import SimClock
from gripkit.commands._flags import with_flags
from gripkit.drivers.base import GripperLimits, ObjectState
from gripkit.drivers.robotiq.codec import Command, decode_command, rfr_to_force_pct, rsp_to_speed_mm_s
from gripkit.drivers.robotiq.driver import Calibration, CalibrationStore, LinkState, RobotiqGripper, calibration_key
from gripkit.errors import ConfigError, DeviceError, DeviceNotFound, DeviceTimeout, GripperFault, LimitError, UsageError
from gripkit.sim.gripper_model import MOVING_CURRENT_MA, ElasticObject, GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator

FULL_SPEED = 150.0
POLL_S = 0.02
"""Tests poll every 20 simulated ms (the driver's 5 ms would cost real exchanges, not add precision)."""


class RecordingModel(GripperModel):
    """The real model, remembering every command block written to it."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.commands: list[Command] = []

    def write_command(self, registers: list[int]) -> None:
        self.commands.append(decode_command(registers))
        super().write_command(registers)


@dataclass
class Bench:
    """One emulated gripper served on one transport, and the drivers opened on it."""

    transport: str
    clock: SimClock
    model: RecordingModel
    emulator: RobotiqEmulator
    address: str | tuple[str, int]
    grippers: list[RobotiqGripper] = field(default_factory=list)

    def open(self, **kwargs: object) -> RobotiqGripper:
        kwargs.setdefault("clock", self.clock)
        if self.transport == "tcp":
            assert isinstance(self.address, tuple)
            gripper = RobotiqGripper.open_tcp(*self.address, **kwargs)  # type: ignore[arg-type]
        else:
            assert isinstance(self.address, str)
            gripper = RobotiqGripper.open_serial(self.address, **kwargs)  # type: ignore[arg-type]
        gripper.poll_s = POLL_S
        self.grippers.append(gripper)
        return gripper

    def active(self, **kwargs: object) -> RobotiqGripper:
        gripper = self.open(**kwargs)
        gripper.activate()
        return gripper


def serve(emulator: RobotiqEmulator, transport: str) -> str | tuple[str, int]:
    return emulator.serve_tcp() if transport == "tcp" else emulator.serve_pty()


@pytest.fixture(params=["tcp", "pty"])
def transport(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def bench(transport: str) -> Iterator[Bench]:
    clock = SimClock()
    model = RecordingModel("2F-85", clock, activation_s=0.5)
    emulator = RobotiqEmulator(model).start()
    bench = Bench(transport, clock, model, emulator, serve(emulator, transport))
    yield bench
    for gripper in bench.grippers:
        gripper.close()
    emulator.stop()


# ------------------------------------------------------------------------- connect and activate
def test_connecting_reads_only_the_status(bench: Bench) -> None:
    gripper = bench.open()
    assert bench.emulator.requests == 1
    assert bench.model.commands == []
    assert not gripper.status().activated
    assert gripper.link_state is LinkState.OPERATIONAL


def test_activation_resets_then_activates_and_waits_for_gsta_3(bench: Bench) -> None:
    gripper = bench.open()
    status = gripper.activate()
    assert status.activated and not status.activating and status.fault == 0
    assert [(c.rACT, c.rGTO) for c in bench.model.commands] == [(0, 0), (1, 0)]
    assert bench.clock.now() >= bench.model.activation_s
    assert bench.model.status().gSTA == 3


def test_an_active_gripper_is_left_alone_by_activate_and_by_a_new_connection(bench: Bench) -> None:
    gripper = bench.active()
    gripper.move_and_wait(30.0, speed_mm_s=FULL_SPEED)
    written = len(bench.model.commands)
    assert gripper.activate().activated
    gripper.close()

    restarted = bench.open()  # a host restart: a new driver on the same gripper
    status = restarted.activate()
    assert status.activated
    assert len(bench.model.commands) == written  # nothing written: no reset, no motion
    assert abs(status.opening_mm - 30.0) < 0.5
    assert restarted.stop().opening_mm == pytest.approx(status.opening_mm)


def test_moving_before_activation_is_refused_without_sending(bench: Bench) -> None:
    gripper = bench.open()
    before = bench.emulator.requests
    with pytest.raises(GripperFault, match="not activated; activate it first") as refused:
        gripper.move(40.0)
    assert bench.emulator.requests == before
    assert "activate it (`gripkit gripper activate`) first" in with_flags(refused.value), "the CLI names the command"


# --------------------------------------------------------------------------------------- moves
def test_move_is_one_exchange_and_wait_checks_the_echo(bench: Bench) -> None:
    gripper = bench.active()
    before = bench.emulator.requests
    sent = gripper.move(50.0, speed_mm_s=FULL_SPEED, force_pct=10.0)
    assert bench.emulator.requests == before + 1
    assert sent.going and sent.requested_counts == bench.model.commands[-1].rPR
    final = gripper.wait_motion()
    assert final.object is ObjectState.AT_TARGET
    assert final.requested_counts == bench.model.commands[-1].rPR
    assert abs(final.opening_mm - 50.0) < 0.4
    assert final.current_ma == 0.0


def test_successive_moves_do_not_finish_on_a_stale_at_target(bench: Bench) -> None:
    gripper = bench.active()
    for opening in (20.0, 70.0, 45.0):
        status = gripper.move_and_wait(opening, speed_mm_s=FULL_SPEED)
        assert status.object is ObjectState.AT_TARGET
        assert abs(status.opening_mm - opening) < 0.4


def test_closing_on_an_object_stops_in_contact_with_current_up(bench: Bench) -> None:
    bench.model.load = ElasticObject(width_mm=40.0, stiffness_n_per_mm=20.0)
    gripper = bench.active()
    moving = gripper.move(5.0, speed_mm_s=FULL_SPEED, force_pct=50.0)
    bench.clock.advance(0.05)
    assert gripper.status().object is ObjectState.MOVING
    assert moving.current_ma < MOVING_CURRENT_MA + 1
    held = gripper.wait_motion()
    assert held.object is ObjectState.CONTACT_CLOSING
    assert 30.0 < held.opening_mm < 40.0  # pressed into the object, far from the 5 mm target
    assert held.current_ma > MOVING_CURRENT_MA
    firmer = gripper.move_and_wait(5.0, speed_mm_s=FULL_SPEED, force_pct=100.0)
    assert firmer.opening_mm < held.opening_mm and firmer.current_ma > held.current_ma


def test_stop_keeps_the_grip_on_an_object(bench: Bench) -> None:
    bench.model.load = ElasticObject(width_mm=40.0)
    gripper = bench.active()
    held = gripper.move_and_wait(5.0, speed_mm_s=FULL_SPEED, force_pct=40.0)
    written = len(bench.model.commands)
    stopped = gripper.stop()
    assert len(bench.model.commands) == written  # command left as it is: the gripper keeps squeezing
    assert stopped.object is ObjectState.CONTACT_CLOSING and stopped.current_ma == held.current_ma
    bench.clock.advance(1.0)
    assert gripper.status().opening_mm == pytest.approx(held.opening_mm)


def test_stop_while_moving_halts_the_fingers_without_opening(bench: Bench) -> None:
    gripper = bench.active()
    gripper.move(0.0, speed_mm_s=20.0)
    bench.clock.advance(0.5)
    stopped = gripper.stop()
    assert bench.model.commands[-1].rGTO == 0 and bench.model.commands[-1].rACT == 1
    assert not stopped.going
    bench.clock.advance(2.0)
    later = gripper.status()
    assert later.opening_mm == pytest.approx(stopped.opening_mm)
    assert 70.0 < later.opening_mm < 85.0
    assert gripper.wait_motion().opening_mm == pytest.approx(stopped.opening_mm)  # nothing to wait for


# -------------------------------------------------------------------------------------- limits
def test_requests_outside_the_limits_send_nothing(bench: Bench) -> None:
    limits = GripperLimits(min_opening_mm=20.0, max_opening_mm=80.0, max_speed_mm_s=50.0, max_force_pct=40.0)
    gripper = bench.active(limits=limits)
    before = bench.emulator.requests
    for bad in (
        {"opening_mm": 19.9},
        {"opening_mm": 80.1},
        {"opening_mm": float("nan")},
        {"opening_mm": 40.0, "speed_mm_s": 50.1},
        {"opening_mm": 40.0, "force_pct": 40.1},
        {"opening_mm": 40.0, "speed_mm_s": 10.0},  # within the limits, but slower than a 2F-85 can go
    ):
        with pytest.raises(LimitError):
            gripper.move(**bad)  # type: ignore[arg-type]
    assert bench.emulator.requests == before


def test_no_command_ever_leaves_the_limits(bench: Bench) -> None:
    limits = GripperLimits(min_opening_mm=20.0, max_opening_mm=80.0, max_speed_mm_s=50.0, max_force_pct=40.0)
    gripper = bench.active(limits=limits)
    requests = [
        (20.0, None, None),
        (80.0, 50.0, 40.0),
        (20.04, 20.0, 0.0),
        (79.97, 33.3, 39.99),
        (50.0, None, 7.0),
    ]
    for opening, speed, force in requests:
        gripper.move(opening, speed_mm_s=speed, force_pct=force)
    moves = [c for c in bench.model.commands if c.rGTO]
    assert len(moves) == len(requests)
    for command in moves:
        opening = 85.0 * (230 - command.rPR) / (230 - 3)
        assert 20.0 <= opening <= 80.0
        assert rsp_to_speed_mm_s(command.rSP, gripper.profile) <= 50.0
        assert rfr_to_force_pct(command.rFR) <= 40.0
    status = gripper.move_and_wait(20.0)
    assert status.opening_mm >= 20.0 - 0.2


def test_limits_the_model_cannot_honour_are_refused_at_connect(bench: Bench) -> None:
    with pytest.raises(LimitError, match="stroke"):
        bench.open(limits=GripperLimits(0.0, 90.0, 100.0, 50.0))
    with pytest.raises(LimitError, match="slower than 20"):
        bench.open(limits=GripperLimits(0.0, 80.0, 10.0, 50.0))


def test_defaults_are_half_speed_and_a_modest_force(bench: Bench) -> None:
    gripper = bench.active(limits=GripperLimits(0.0, 85.0, 100.0, 20.0))
    assert gripper.default_speed_mm_s == 50.0
    assert gripper.default_force_pct == 20.0
    gripper.move(40.0)
    command = bench.model.commands[-1]
    assert rsp_to_speed_mm_s(command.rSP, gripper.profile) <= 50.0
    assert rfr_to_force_pct(command.rFR) <= 20.0


# -------------------------------------------------------------------------------------- faults
def test_a_latched_fault_is_refused_then_recovered_by_reset(bench: Bench) -> None:
    gripper = bench.active()
    bench.emulator.raise_fault(0x0E)
    with pytest.raises(GripperFault, match=r"0x0E \(overcurrent\).*recover by activating it with a reset") as refused:
        gripper.activate()
    assert refused.value.code == 0x0E
    assert "with a reset (`gripkit gripper activate --reset`)" in with_flags(refused.value)
    with pytest.raises(GripperFault, match="0x0E"):
        gripper.move(30.0)
    status = gripper.activate(reset=True)
    assert status.activated and status.fault == 0
    assert gripper.move_and_wait(30.0, speed_mm_s=FULL_SPEED).object is ObjectState.AT_TARGET


def test_a_major_fault_during_motion_raises_from_wait(bench: Bench) -> None:
    gripper = bench.active()
    gripper.move(0.0, speed_mm_s=20.0)
    bench.clock.advance(0.2)
    bench.emulator.raise_fault(0x0C)
    with pytest.raises(GripperFault, match="internal fault") as raised:
        gripper.wait_motion()
    assert raised.value.code == 0x0C


def test_a_minor_fault_does_not_stop_the_motion(bench: Bench) -> None:
    gripper = bench.active()
    bench.model.raise_fault(0x08, clear_after_s=0.1)
    assert gripper.status().fault == 0x08 and not gripper.status().fault_major
    assert gripper.move_and_wait(40.0, speed_mm_s=FULL_SPEED).object is ObjectState.AT_TARGET
    assert gripper.status().fault == 0


def test_a_motion_that_never_ends_times_out_on_the_injected_clock(bench: Bench) -> None:
    gripper = bench.active()
    gripper.move(0.0, speed_mm_s=20.0)  # 85 mm at 20 mm/s takes about 4 s
    with pytest.raises(DeviceTimeout, match="motion did not finish within 1 s"):
        gripper.wait_motion(timeout_s=1.0)


# --------------------------------------------------------------------- transport failures
def test_wrong_slave_id_times_out_naming_port_baud_and_id(bench: Bench) -> None:
    with pytest.raises(DeviceTimeout) as raised:
        bench.open(slave_id=7)
    message = str(raised.value)
    assert "slave id 7" in message and "see the device listing" in message
    assert with_flags(raised.value).endswith("see the device listing (`gripkit devices`)")
    if bench.transport == "pty":
        assert str(bench.address) in message and "115200 baud" in message
    else:
        assert f"{bench.address[0]}:{bench.address[1]}" in message
    assert bench.emulator.requests == 0  # the emulator, like the gripper, stays silent


def test_nothing_attached_to_a_port_times_out() -> None:
    master, slave = pty.openpty()
    try:
        path = os.ttyname(slave)
        with pytest.raises(DeviceTimeout, match=rf"{path} \(115200 baud, slave id 9\).*nothing answered"):
            RobotiqGripper.open_serial(path, clock=SimClock())
    finally:
        os.close(master)
        os.close(slave)


def test_missing_serial_port_is_device_not_found() -> None:
    with pytest.raises(
        DeviceNotFound, match=r"/dev/ttyUSB97 \(115200 baud, slave id 9\).*no such serial port"
    ):
        RobotiqGripper.open_serial("/dev/ttyUSB97")


def test_refused_tcp_connection_is_device_not_found() -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(DeviceNotFound, match=rf"127.0.0.1:{port}.*connection refused"):
        RobotiqGripper.open_tcp("127.0.0.1", port)


def test_a_busy_port_names_the_problem() -> None:
    emulator = RobotiqEmulator(GripperModel(clock=SimClock())).start()
    try:
        path = emulator.serve_pty()
        with serial.Serial(path, exclusive=True), pytest.raises(DeviceError, match=f"{path}.*busy"):
            RobotiqGripper.open_serial(path)
    finally:
        emulator.stop()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork to drop privileges")
def test_permission_denied_hints_at_the_dialout_group() -> None:
    master, slave = pty.openpty()
    path = os.ttyname(slave)
    os.chmod(path, 0o600)
    read_end, write_end = os.pipe()
    child = os.fork()
    if child == 0:  # pragma: no cover - runs in the child
        os.close(read_end)
        try:
            if os.getuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
            RobotiqGripper.open_serial(path)
            message = "opened"
        except DeviceError as exc:
            message = f"{type(exc).__name__}: {exc}"
        except BaseException as exc:  # noqa: BLE001 - report whatever happened to the parent
            message = f"unexpected {exc!r}"
        os.write(write_end, message.encode())
        os._exit(0)
    os.close(write_end)
    os.waitpid(child, 0)
    message = os.read(read_end, 4096).decode()
    os.close(read_end)
    os.close(master)
    os.close(slave)
    assert message.startswith("DeviceError: ")
    assert path in message and "permission denied" in message and "dialout" in message


def test_retries_recover_from_dropped_and_corrupted_replies(bench: Bench) -> None:
    gripper = bench.active(retries=2)
    bench.emulator.drop_replies(2)
    assert gripper.status().activated
    bench.emulator.corrupt_replies(2)
    assert gripper.move(30.0).going
    bench.emulator.drop_replies(1)
    bench.emulator.corrupt_replies(1)
    assert gripper.wait_motion().object is ObjectState.AT_TARGET
    assert gripper.link_state is LinkState.OPERATIONAL


def test_too_many_lost_replies_fail_the_exchange(bench: Bench) -> None:
    gripper = bench.active(retries=1)
    bench.emulator.drop_replies(2)
    with pytest.raises(DeviceTimeout, match="status read failed after 2 attempts: the gripper stopped answering"):
        gripper.status()
    assert gripper.link_state is LinkState.OPERATIONAL  # one failed exchange is not a faulted link
    assert gripper.status().activated


def test_slow_replies_within_the_timeout_are_fine_and_beyond_it_fail(bench: Bench) -> None:
    gripper = bench.active(timeout_s=0.2, retries=0)
    bench.emulator.delay_replies(0.02)
    assert gripper.status().activated
    bench.emulator.delay_replies(0.3)
    with pytest.raises(DeviceTimeout):
        gripper.status()
    bench.emulator.delay_replies(0.0)
    time.sleep(0.2)  # let the late reply arrive and be thrown away, as after a real hiccup
    assert gripper.status().activated


def test_the_link_faults_after_three_failed_exchanges_and_recovers(bench: Bench) -> None:
    gripper = bench.active(retries=1)
    bench.emulator.go_silent()
    for expected in (LinkState.OPERATIONAL, LinkState.OPERATIONAL, LinkState.FAULTED, LinkState.FAULTED):
        with pytest.raises(DeviceTimeout):
            gripper.status()
        assert gripper.link_state is expected
    bench.emulator.go_silent(False)
    assert gripper.status().activated
    assert gripper.link_state is LinkState.OPERATIONAL


# ------------------------------------------------------------------------------ injected time
def test_sim_clock_runs_activation_and_motion_faster_than_real_time(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = SimClock()
    model = GripperModel(clock=clock, activation_s=10.0)
    with RobotiqEmulator(model) as emulator:
        host, port = emulator.serve_tcp()
        with RobotiqGripper.open_tcp(host, port, clock=clock) as gripper:

            def no_real_sleep(seconds: float) -> None:
                raise AssertionError(f"time.sleep({seconds}) called: waits must use the injected clock")

            monkeypatch.setattr(time, "sleep", no_real_sleep)
            assert gripper.activate(timeout_s=20.0).activated
            assert gripper.move_and_wait(0.0, speed_mm_s=20.0, timeout_s=10.0).object is ObjectState.AT_TARGET
    assert clock.now() >= 10.0 + 85.0 / 20.0  # simulated seconds that passed without real sleeping


def test_two_emulated_grippers_in_one_process(transport: str) -> None:
    clock = SimClock()
    models = [GripperModel(clock=clock), GripperModel(clock=clock, load=ElasticObject(30.0))]
    emulators = [RobotiqEmulator(model).start() for model in models]
    try:
        grippers = [
            RobotiqGripper.open_tcp(*emulator.serve_tcp(), clock=clock, name=f"agent {i + 1}")
            if transport == "tcp"
            else RobotiqGripper.open_serial(emulator.serve_pty(), clock=clock, name=f"agent {i + 1}")
            for i, emulator in enumerate(emulators)
        ]
        for gripper in grippers:
            gripper.poll_s = POLL_S
            gripper.activate()
            gripper.move(10.0, speed_mm_s=FULL_SPEED)
        finals = [gripper.wait_motion() for gripper in grippers]
        assert finals[0].object is ObjectState.AT_TARGET and abs(finals[0].opening_mm - 10.0) < 0.4
        assert finals[1].object is ObjectState.CONTACT_CLOSING and finals[1].opening_mm > 25.0
        for gripper in grippers:
            gripper.close()
    finally:
        for emulator in emulators:
            emulator.stop()


# -------------------------------------------------------------------------------- calibration
def test_calibrate_reads_both_ends_and_reopens(transport: str, tmp_path: Path) -> None:
    clock = SimClock()
    model = GripperModel(clock=clock, counts_open=6, counts_closed=221)
    with RobotiqEmulator(model) as emulator:
        address = serve(emulator, transport)
        gripper = (
            RobotiqGripper.open_tcp(*address, clock=clock)  # type: ignore[misc]
            if transport == "tcp"
            else RobotiqGripper.open_serial(address, clock=clock)  # type: ignore[arg-type]
        )
        with gripper:
            gripper.poll_s = POLL_S
            gripper.activate()
            calibration = gripper.calibrate()
            assert calibration == Calibration(6, 221)
            assert gripper.calibration == calibration
            assert gripper.status().opening_mm == 85.0
            store = CalibrationStore(tmp_path / "cal" / "calibration.json")
            store.save(gripper.calibration_key, calibration, model=gripper.model)
            assert CalibrationStore(store.path).load(gripper.calibration_key) == calibration
            assert gripper.move_and_wait(42.5, speed_mm_s=FULL_SPEED).position_counts == round((6 + 221) / 2)


def test_calibration_refuses_narrow_limits_and_objects_in_the_jaws(bench: Bench) -> None:
    narrow = bench.active(limits=GripperLimits(10.0, 85.0, 150.0, 100.0))
    before = bench.emulator.requests
    with pytest.raises(LimitError, match="fully open and closed"):
        narrow.calibrate()
    assert bench.emulator.requests == before
    narrow.close()
    bench.model.load = ElasticObject(30.0)
    with pytest.raises(DeviceError, match="empty the jaws"):
        bench.open().calibrate()


def test_calibration_store_keys_files_and_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert calibration_key("SN123", "/dev/ttyUSB0", 9) == "SN123"
    assert calibration_key(None, "/dev/ttyUSB0", 9) == "/dev/ttyUSB0:9"
    monkeypatch.setenv("GRIPKIT_CALIBRATION", str(tmp_path / "env.json"))
    store = CalibrationStore()
    assert store.path == tmp_path / "env.json"
    assert store.load("SN123") is None
    store.save("SN123", Calibration(4, 229))
    store.save("/dev/ttyUSB0:9", Calibration(3, 230))
    assert store.load("SN123") == Calibration(4, 229)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ConfigError, match="bad.json"):
        CalibrationStore(tmp_path / "bad.json").load("SN123")
    (tmp_path / "odd.json").write_text('{"version": 1, "grippers": {"SN1": {"counts_open": 9}}}')
    with pytest.raises(ConfigError, match="'SN1' is malformed"):
        CalibrationStore(tmp_path / "odd.json").load("SN1")


# ------------------------------------------------------------------------- implausible calibrations
def test_a_calibration_no_2f85_reads_is_refused_and_not_stored(transport: str, tmp_path: Path) -> None:
    """A gripper whose ends read 0 and 255 counts (blocked, or not a 2F-85): `close` would report 20 mm while the
    fingers stood at 13 mm. The calibration says so in one line and nothing is stored or kept."""
    clock = SimClock()
    model = GripperModel(clock=clock, counts_open=0, counts_closed=255)
    with RobotiqEmulator(model) as emulator:
        address = serve(emulator, transport)
        gripper = (
            RobotiqGripper.open_tcp(*address, clock=clock)  # type: ignore[misc]
            if transport == "tcp"
            else RobotiqGripper.open_serial(address, clock=clock)  # type: ignore[arg-type]
        )
        with gripper:
            gripper.poll_s = POLL_S
            gripper.activate()
            with pytest.raises(DeviceError) as refused:
                gripper.calibrate()
            assert "0 counts open and 255 closed are outside what a 2F-85 reads (0..18 open, 215..245 closed)" in (
                str(refused.value)) and "nothing stored" in str(refused.value)
            assert gripper.calibration == Calibration(3, 230), "the nominal counts stay"


@pytest.mark.parametrize(("ends", "model"), [((0, 255), "2F-85"), ((40, 230), "2F-85"), ((3, 150), "2F-140")])
def test_an_implausible_stored_calibration_is_refused_on_load(tmp_path: Path, ends, model: str) -> None:
    path = tmp_path / "calibration.json"
    CalibrationStore(path).save("GR-7", Calibration(*ends), model=model)
    with pytest.raises(ConfigError) as refused:
        CalibrationStore(path).load("GR-7", model=model)
    message = str(refused.value)
    assert str(path) in message and "'GR-7'" in message and f"{ends[0]} counts open and {ends[1]} closed" in message
    assert "\n" not in message
    with pytest.raises(ConfigError, match="outside what a"):  # the model it was recorded with, if none is asked
        CalibrationStore(path).load("GR-7")


def test_the_driver_refuses_an_implausible_calibration_handed_to_it(bench: Bench) -> None:
    with pytest.raises(UsageError, match="calibration refused: 0 counts open and 255 closed"):
        bench.open(calibration=Calibration(0, 255))


# ----------------------------------------------------------------------------- a status that lies
class LyingModel(RecordingModel):
    """A gripper whose status says "at target" at 230 counts (closed) whatever it was asked for."""

    def status(self):
        real = super().status()
        return replace(real, gPO=230) if real.gOBJ == 3 and self.lying else real

    lying = False


def test_a_status_at_target_far_from_the_request_is_a_fault(transport: str) -> None:
    clock = SimClock()
    model = LyingModel("2F-85", clock, activation_s=0.1)
    with RobotiqEmulator(model) as emulator:
        bench = Bench(transport, clock, model, emulator, serve(emulator, transport))
        gripper = bench.active(limits=GripperLimits(20.0, 85.0, 150.0, 100.0))
        try:
            gripper.move_and_wait(60.0, speed_mm_s=FULL_SPEED)
            model.lying = True
            with pytest.raises(GripperFault) as lie:
                gripper.move_and_wait(37.8, speed_mm_s=FULL_SPEED)
            message = str(lie.value)
            assert "reports at its target with the fingers at 230 counts (0.0 mm), but was asked for" in message
            assert "\n" not in message
        finally:
            gripper.close()


def test_a_stop_on_contact_past_the_target_or_inside_the_minimum_is_a_fault(bench: Bench) -> None:
    """Closing stops on contact before its target, never past it; and whatever a status claims, fingers inside
    `min_opening_mm` after a motion are a fault, not a result."""
    gripper = bench.active(limits=GripperLimits(20.0, 85.0, 150.0, 100.0))
    gripper.move_and_wait(60.0, speed_mm_s=FULL_SPEED)
    honest = RecordingModel.status
    bench.model.status = lambda: replace(honest(bench.model), gOBJ=2, gPO=229)  # type: ignore[method-assign]
    with pytest.raises(GripperFault, match="stopped on contact while closing with the fingers at 229 counts"):
        gripper.move_and_wait(40.0, speed_mm_s=FULL_SPEED)
    bench.model.status = lambda: replace(honest(bench.model), gOBJ=1, gPO=229)  # type: ignore[method-assign]
    with pytest.raises(GripperFault, match=r"the fingers stand at 0\.4 mm \(229 counts\), inside the 20 mm limit"):
        gripper.move_and_wait(40.0, speed_mm_s=FULL_SPEED)
