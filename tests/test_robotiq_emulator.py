"""The emulated gripper: the model's state machine and physics on a SimClock, and the slave's wire behaviour
checked with raw RTU frames (the manual's reference frames) over TCP and over the pseudo-terminal."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest
import serial

from gripkit.clock import SimClock
from gripkit.drivers.robotiq import codec
from gripkit.drivers.robotiq.codec import Command, Status
from gripkit.sim.gripper_model import HOLDING_BASE_MA, HOLDING_MA_PER_N, ElasticObject, GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator
from tests import rtu_frames as rtu

ACTIVATE = Command(rACT=1)


def write(model: GripperModel, command: Command) -> None:
    model.write_command(codec.encode_command(command))


def active_model(clock: SimClock, **kwargs: object) -> GripperModel:
    model = GripperModel("2F-85", clock, **kwargs)  # type: ignore[arg-type]
    write(model, ACTIVATE)
    clock.advance(model.activation_s)
    assert model.status().gSTA == 3
    return model


# ------------------------------------------------------------------------------------- the model
def test_activation_takes_its_time_and_sweeps_the_fingers() -> None:
    clock = SimClock()
    model = GripperModel("2F-85", clock, activation_s=1.2)
    assert model.status() == Status(gPO=3)
    write(model, ACTIVATE)
    openings = []
    for _ in range(11):
        clock.advance(0.1)
        status = model.status()
        assert (status.gACT, status.gSTA, status.gFLT) == (1, 1, 0)
        openings.append(model.opening_mm())
    assert min(openings) < 5.0 and max(openings) > 80.0  # fully closed and fully open on the way
    clock.advance(0.11)
    assert model.status().gSTA == 3 and model.opening_mm() == 85.0
    assert model.status().gGTO == 0 and model.status().gOBJ == 0


def test_go_before_activation_warns_0x07_and_during_activation_0x05() -> None:
    clock = SimClock()
    model = GripperModel("2F-85", clock)
    write(model, Command(rGTO=1, rPR=255))
    assert model.status().gFLT == 0x07
    write(model, Command(rACT=1, rGTO=1, rPR=255, rSP=255, rFR=255))  # the manual's "close" frame from reset
    clock.advance(0.5)
    assert model.status().gFLT == 0x05 and model.status().gGTO == 0
    clock.advance(0.5)
    assert model.status().gFLT == 0
    clock.advance(1.0)
    assert model.status() == Status(gACT=1, gGTO=1, gSTA=3, gOBJ=3, gPR=255, gPO=230)


def test_fingers_travel_at_the_commanded_speed_and_echo_the_request() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=0))  # 85 mm at the minimum 20 mm/s: 4.25 s
    assert model.status().gPR == 230 and model.status().gOBJ == 0
    clock.advance(2.125)
    assert model.opening_mm() == pytest.approx(42.5, abs=0.1)
    assert model.status().gCU > 0
    clock.advance(2.2)
    assert model.status().gOBJ == 3 and model.opening_mm() == 0.0 and model.status().gCU == 0


def test_closing_on_an_object_stops_at_the_force_limit() -> None:
    clock = SimClock()
    model = active_model(clock, load=ElasticObject(width_mm=40.0, stiffness_n_per_mm=20.0))
    write(model, Command(rACT=1, rGTO=1, rPR=255, rSP=255, rFR=255))
    clock.advance(1.0)
    status = model.status()
    assert status.gOBJ == 2
    assert model.opening_mm() == pytest.approx(40.0 - 235.0 / 20.0, abs=0.01)  # 235 N into 20 N/mm
    assert status.gCU == round((HOLDING_BASE_MA + 235.0 * HOLDING_MA_PER_N) / 10)
    write(
        model, Command(rACT=1, rGTO=1, rPR=255, rSP=255, rFR=0)
    )  # a lighter grip would not have gone as far
    clock.advance(0.1)
    assert model.status().gOBJ == 2


def test_an_object_that_goes_away_lets_the_fingers_reach_the_target() -> None:
    clock = SimClock()
    model = active_model(clock, load=ElasticObject(width_mm=40.0))
    write(model, Command(rACT=1, rGTO=1, rPR=200, rSP=255, rFR=100))
    clock.advance(1.0)
    assert model.status().gOBJ == 2
    model.load = None  # dropped
    clock.advance(1.0)
    assert model.status().gOBJ == 3 and model.status().gPO == 200


def test_a_new_request_resets_gobj_at_once() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=100, rSP=255))
    clock.advance(1.0)
    assert model.status().gOBJ == 3
    write(model, Command(rACT=1, rGTO=1, rPR=50, rSP=255))
    assert model.status().gPR == 50 and model.status().gOBJ == 0  # no stale "at target" with the new echo


def test_clearing_rgto_stops_the_fingers_where_they_are() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=0))
    clock.advance(1.0)
    write(model, Command(rACT=1, rGTO=0, rPR=230, rSP=0))
    where = model.opening_mm()
    clock.advance(2.0)
    assert model.opening_mm() == where and model.status().gGTO == 0


def test_major_faults_latch_until_ract_falls_and_rises() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=0))
    clock.advance(0.5)
    model.raise_fault(0x0E)
    where = model.opening_mm()
    clock.advance(1.0)
    assert model.opening_mm() == where  # stopped
    write(model, Command(rACT=1, rGTO=1, rPR=100))  # rACT stays high: still latched
    assert model.status().gFLT == 0x0E and model.status().gGTO == 0
    write(model, Command())
    assert model.status().gFLT == 0 and model.status().gSTA == 0 and model.status().gACT == 0
    write(model, ACTIVATE)
    clock.advance(model.activation_s)
    assert model.status().gSTA == 3


def test_minor_faults_clear_by_themselves() -> None:
    clock = SimClock()
    model = active_model(clock)
    model.raise_fault(0x08, clear_after_s=2.0)
    clock.advance(1.0)
    assert model.status().gFLT == 0x08
    clock.advance(1.0)
    assert model.status().gFLT == 0
    with pytest.raises(ValueError):
        model.raise_fault(0x10)


def test_auto_release_opens_slowly_then_latches_0x0f() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=255))
    clock.advance(1.0)
    write(model, Command(rACT=1, rGTO=1, rATR=1, rARD=1, rPR=230, rSP=255))
    clock.advance(1.0)
    assert model.status().gFLT == 0x0B and model.status().gSTA == 0
    assert model.opening_mm() == pytest.approx(20.0, abs=0.1)  # the minimum 20 mm/s, whatever rSP says
    clock.advance(4.0)
    assert model.status().gFLT == 0x0F and model.opening_mm() == 85.0


def test_time_only_moves_forward_and_opening_can_be_read_at_a_time() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=0))
    start = clock.now()
    assert model.opening_mm(start + 1.0) == pytest.approx(65.0, abs=0.1)
    assert model.opening_mm(start + 0.5) == pytest.approx(65.0, abs=0.1)  # the past is not replayed
    model.advance_to(start)
    assert model.opening_mm(start + 1.0) == pytest.approx(65.0, abs=0.1)


def test_the_model_is_safe_to_read_from_several_threads() -> None:
    clock = SimClock()
    model = active_model(clock)
    write(model, Command(rACT=1, rGTO=1, rPR=230, rSP=0))
    seen: list[list[int]] = [[], []]

    def reader(index: int) -> None:
        for _ in range(300):
            seen[index].append(model.status().gPO)

    threads = [threading.Thread(target=reader, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for _ in range(300):
        clock.advance(0.01)
        model.opening_mm()
    for thread in threads:
        thread.join()
    for positions in seen:
        assert positions == sorted(positions)  # closing: never seen going backwards


# ------------------------------------------------------------------------------- raw RTU frames
class RawLink:
    """A byte pipe to the emulator that speaks the codec's frames, with a short reply timeout."""

    def __init__(self, emulator: RobotiqEmulator, transport: str) -> None:
        if transport == "tcp":
            self._socket: socket.socket | None = socket.create_connection(emulator.serve_tcp(), timeout=1.0)
            self._serial: serial.Serial | None = None
        else:
            self._socket = None
            self._serial = serial.Serial(emulator.serve_pty(), 115200, timeout=0.2)

    def ask(self, frame: bytes, reply_length: int) -> bytes:
        """Send a frame; return the reply (b"" when the slave stays silent for 0.2 s)."""
        if self._socket is not None:
            self._socket.sendall(frame)
            self._socket.settimeout(0.2)
            data = b""
            try:
                while len(data) < reply_length:
                    chunk = self._socket.recv(reply_length - len(data))
                    if not chunk:
                        break
                    data += chunk
            except TimeoutError:
                pass
            return data
        assert self._serial is not None
        self._serial.write(frame)
        return self._serial.read(reply_length)

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
        if self._serial is not None:
            self._serial.close()


@pytest.fixture(params=["tcp", "pty"])
def link(request: pytest.FixtureRequest) -> Iterator[tuple[RobotiqEmulator, RawLink]]:
    clock = SimClock()
    with RobotiqEmulator(GripperModel("2F-85", clock)) as emulator:
        raw = RawLink(emulator, request.param)
        yield emulator, raw
        raw.close()


def test_reference_frames_get_the_reference_replies(link: tuple[RobotiqEmulator, RawLink]) -> None:
    emulator, raw = link
    activate = bytes.fromhex("09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1")
    assert raw.ask(activate, 8) == bytes.fromhex("09 10 03 E8 00 03 01 30")
    fc04 = raw.ask(bytes.fromhex("09 04 07 D0 00 03 B1 CE"), 11)
    fc03 = raw.ask(bytes.fromhex("09 03 07 D0 00 03 04 0E"), 11)
    status = codec.decode_status(rtu.parse_read_response(fc04)[1])
    assert (status.gACT, status.gSTA) == (1, 1)  # activation in progress
    assert rtu.parse_read_response(fc03, codec.FC_READ_HOLDING)[1] == rtu.parse_read_response(fc04)[1]
    assert emulator.requests == 3


def test_fc23_writes_then_reads_in_one_exchange(link: tuple[RobotiqEmulator, RawLink]) -> None:
    emulator, raw = link
    emulator.model.clock.advance(1.0)  # type: ignore[attr-defined]
    raw.ask(rtu.build_write_request(9, 1000, codec.encode_command(ACTIVATE)), 8)
    emulator.model.clock.advance(1.0)  # type: ignore[attr-defined]
    values = codec.encode_command(Command(rACT=1, rGTO=1, rPR=0x80, rSP=0xFF, rFR=0x10))
    reply = raw.ask(rtu.build_read_write_request(9, 2000, 3, 1000, values), 11)
    status = codec.decode_status(rtu.parse_read_response(reply, codec.FC_READ_WRITE)[1])
    assert (status.gSTA, status.gGTO, status.gPR, status.gOBJ) == (3, 1, 0x80, 0)


def test_silent_where_a_real_gripper_is_silent(link: tuple[RobotiqEmulator, RawLink]) -> None:
    emulator, raw = link
    assert raw.ask(rtu.build_read_request(8, 2000, 3), 11) == b""  # another slave id
    bad_crc = bytearray(rtu.build_read_request(9, 2000, 3))
    bad_crc[-1] ^= 0x55
    assert raw.ask(bytes(bad_crc), 11) == b""
    assert raw.ask(rtu.build_write_request(9, 2000, [0, 0, 0]), 8) == b""  # status block is read-only
    assert raw.ask(rtu.build_read_request(9, 3000, 3), 11) == b""  # no such register
    assert emulator.model.command() == Command()
    reply = raw.ask(rtu.build_read_request(9, 2000, 3), 11)  # and it still answers good requests
    assert rtu.parse_read_response(reply)[0] == 9


def test_injected_reply_faults_on_the_wire(link: tuple[RobotiqEmulator, RawLink]) -> None:
    emulator, raw = link
    request = rtu.build_read_request(9, 2000, 3)
    emulator.corrupt_replies(1)
    corrupted = raw.ask(request, 11)
    assert len(corrupted) == 11 and not codec.check_crc(corrupted)
    emulator.drop_replies(1)
    assert raw.ask(request, 11) == b""
    emulator.go_silent()
    assert raw.ask(rtu.build_write_request(9, 1000, codec.encode_command(ACTIVATE)), 8) == b""
    assert emulator.model.command() == Command()  # a silent gripper receives nothing either
    emulator.go_silent(False)
    assert codec.check_crc(raw.ask(request, 11))
