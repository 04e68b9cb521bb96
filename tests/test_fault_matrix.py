"""The fault matrix: the real Robotiq driver against emulated grippers through more than a thousand injected
faults, drawn from a fixed seed.

Faults: lost, delayed, corrupted (bad CRC) and misaddressed (another slave id) replies, lost requests, a link
that goes silent in the middle of a move, and gripper faults (latched major codes, self-clearing minor ones).
Each one must end in one of two ways: recovered (the driver's retries absorb it and the command lands in the
emulated gripper's registers) or reported (a `GripkitError` of one line naming the gripper and what happened).
Any other exception fails the test. Between the faults come requests drawn around each gripper's limits, some
outside them; every command frame that reaches the emulator is decoded from the wire and none may ask the
fingers for an opening, speed or force outside the `GripperLimits` of the driver that sent it.

Four benches (an emulator, a driver, a clock each) run side by side: the matrix mostly waits for timeouts, so
threads cut its duration, not its work. Short reply timeouts keep it fast; on a loaded machine a retry may
also time out, so a fault within the retry budget may be reported rather than recovered (both are allowed;
the table printed with `-s` shows the split). Faults beyond the budget and latched faults must be reported.
"""

from __future__ import annotations

import math
import random
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

from gripkit.clock import SimClock
from gripkit.drivers.base import GripperLimits
from gripkit.drivers.robotiq.codec import (
    FC_READ_HOLDING,
    FC_READ_INPUT,
    FC_READ_WRITE,
    PROFILES,
    Calibration,
    Command,
    check_crc,
    counts_to_opening_mm,
    decode_command,
    rfr_to_force_pct,
    rsp_to_speed_mm_s,
)
from gripkit.drivers.robotiq.driver import RobotiqGripper
from gripkit.errors import DeviceTimeout, GripkitError, GripperFault, LimitError
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator
from tests.rtu_frames import parse_read_write_request

SEED = 20240610
BENCHES = 4
CASES_PER_BENCH = 260  # 1040 faults in all
CASES_PER_DRIVER = 26  # then a new driver with new limits on the same gripper
TIMEOUT_S = 0.03
RETRIES = 2
BUDGET = RETRIES + 1  # attempts per exchange
POLL_S = 0.02
LATE_S = 0.5
"""A reply delayed beyond the budget: later than all attempts together even when a loaded machine stretches each
attempt's wait (at 4 x 30 ms a stalled thread could still catch it and count the fault as recovered)."""
COUNT_MM = 85.0 / (230 - 3) + 1e-9  # one count: the nearest count, moved inside the limits if it lies outside
KINDS = ("dropped", "delayed", "corrupted", "wrong slave id", "lost request", "silence mid-move", "gripper fault")
MAJOR = (0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F, 0x03)  # 0x03 is no known code: treated as major
MINOR = (0x05, 0x07, 0x08, 0x09)
CALIBRATION = Calibration.default(PROFILES["2F-85"])  # the driver's and the emulated gripper's


def take_frames(buffer: bytes) -> tuple[list[bytes], bytes]:
    """The whole request frames at the front of `buffer` (the bytes of a stream, cut wherever the transport cut
    them), and what is left for the next bytes to complete. The driver sends FC04 reads and FC23 exchanges; bytes
    that start no frame with a valid CRC are skipped one at a time until one does."""
    frames = []
    while len(buffer) >= 2:
        code = buffer[1]
        if code in (FC_READ_HOLDING, FC_READ_INPUT):
            length = 8
        elif code == FC_READ_WRITE:
            if len(buffer) < 11:
                break
            if buffer[10] != 2 * int.from_bytes(buffer[8:10], "big"):  # byte count and register count disagree
                buffer = buffer[1:]
                continue
            length = 13 + buffer[10]
        else:
            buffer = buffer[1:]
            continue
        if len(buffer) < length:
            break
        if not check_crc(buffer[:length]):
            buffer = buffer[1:]
            continue
        frames.append(buffer[:length])
        buffer = buffer[length:]
    return frames, buffer


def command_of(frame: bytes) -> Command:
    return decode_command(parse_read_write_request(frame)[4])


class TappedEmulator(RobotiqEmulator):
    """The emulator, keeping every FC23 request frame it receives, reassembled from the bytes on the wire however
    they were split, and decoded."""

    def __init__(self, model: GripperModel) -> None:
        super().__init__(model)
        self.frames: list[tuple[int, bytes]] = []  # (driver generation, FC23 frame)
        self.generation = 0
        self.in_flight = 0
        """Requests being served: a delayed one lands (and replies) only after its delay."""
        self._stream = b""

    async def _action(self, *args, **kwargs):
        self.in_flight += 1
        try:
            return await super()._action(*args, **kwargs)
        finally:
            self.in_flight -= 1

    def settle(self, timeout_s: float = 10.0) -> None:
        """Wait until no delayed request is still to land: a late write or reply must not fall into the next
        case (it would land over that case's command, or answer its lost request)."""
        deadline = time.monotonic() + timeout_s
        while self.in_flight and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not self.in_flight, "a delayed request never landed"

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        if not sending:
            frames, self._stream = take_frames(self._stream + data)
            self.frames += [(self.generation, f) for f in frames if f[1] == FC_READ_WRITE]
        return super()._trace_packet(sending, data)


def tap_requests(gripper: RobotiqGripper, sent: list[bytes]) -> None:
    """Record every FC23 request frame the driver's client sends, through pymodbus's own packet trace (the other
    end of the wire from the emulator's tap); the driver itself is not changed."""
    transaction = gripper._link.client.transaction
    trace = transaction.trace_packet

    def recording(sending: bool, data: bytes) -> bytes:
        if sending and len(data) > 1 and data[1] == FC_READ_WRITE:
            sent.append(bytes(data))
        return trace(sending, data)

    transaction.trace_packet = recording


@dataclass
class Case:
    kind: str
    count: int  # faulted attempts (or the fault code for "gripper fault")
    op: str
    request: tuple[float, float | None, float | None]

    @property
    def band(self) -> str:
        """"within" or "beyond" the retry budget; "latched" or "minor" for a gripper fault."""
        if self.kind == "gripper fault":
            return "latched" if self.count in MAJOR else "minor"
        return "beyond" if self.count >= BUDGET else "within"


@dataclass
class Tally:
    outcomes: Counter = field(default_factory=Counter)  # (kind, "within"/"beyond", outcome)
    refused: int = 0
    limits: dict[int, GripperLimits] = field(default_factory=dict)


def draw_limits(rng: random.Random) -> GripperLimits:
    low = rng.choice([0.0, rng.uniform(0.0, 40.0)])
    high = rng.choice([85.0, rng.uniform(low + 1.0, 85.0), low + rng.uniform(0.05, 0.6)])  # a count is 0.37 mm
    return GripperLimits(low, high, rng.uniform(20.0, 150.0), rng.uniform(0.5, 100.0))


def draw_request(rng: random.Random, limits: GripperLimits) -> tuple[float, float | None, float | None]:
    lo, hi = limits.min_opening_mm, limits.max_opening_mm
    opening = rng.choice([lo, hi, rng.uniform(lo, hi), rng.uniform(lo, hi), rng.uniform(lo - 3, hi + 3)])
    if rng.random() < 0.03:
        opening = rng.choice([math.nan, math.inf, -1.0, 1e9])
    speed = rng.choice([None, limits.max_speed_mm_s, rng.uniform(20.0, limits.max_speed_mm_s), rng.uniform(5, 160)])
    force = rng.choice([None, limits.max_force_pct, rng.uniform(0.0, limits.max_force_pct), rng.uniform(0, 110)])
    return opening, speed, force


def draw_case(rng: random.Random, limits: GripperLimits) -> Case:
    kind = rng.choice(KINDS)
    request = draw_request(rng, limits)
    if kind == "gripper fault":
        return Case(kind, rng.choice(MAJOR + MINOR), rng.choice(["move", "mid-move", "activate"]), request)
    if kind == "silence mid-move":
        return Case(kind, rng.choice([1, 2, BUDGET]), "mid-move", request)
    return Case(kind, rng.choice([1, 1, 2, BUDGET]), rng.choice(["status", "move", "move+wait", "stop"]), request)


def inject(emulator: RobotiqEmulator, case: Case) -> None:
    if case.kind == "dropped":
        emulator.drop_replies(case.count)
    elif case.kind == "corrupted":
        emulator.corrupt_replies(case.count)
    elif case.kind == "wrong slave id":
        emulator.misaddress_replies(case.count)
    elif case.kind == "lost request":
        emulator.lose_requests(case.count)
    elif case.kind == "delayed":  # within the timeout, or later than every attempt
        emulator.delay_replies(TIMEOUT_S * 0.3 if case.count < BUDGET else LATE_S)


def run_case(
    gripper: RobotiqGripper, emulator: TappedEmulator, model: GripperModel, case: Case
) -> tuple[str, bool]:
    """Inject the fault and do the operation: "recovered" or "reported", and whether a request outside the limits
    was refused first (unsent; the case then goes on with the nearest request inside them)."""
    opening, speed, force = case.request
    in_limits = inside(gripper, opening, speed, force)
    refused = False
    if case.op in ("move", "move+wait", "mid-move") and not in_limits:
        before = emulator.requests
        try:
            gripper.move(opening, speed_mm_s=speed, force_pct=force)
        except LimitError as exc:
            assert "\n" not in str(exc)
            assert emulator.requests == before, "a request outside the limits reached the gripper"
        else:
            raise AssertionError("a request outside the limits was sent")
        refused = True
        opening, speed, force = legal(gripper, opening, speed, force)
        if not any_count_inside(gripper.limits):
            ops = {"gripper fault": "activate", "silence mid-move": "wait"}  # no move can be sent at all
            case = replace(case, op=ops.get(case.kind, "status"))
    try:
        if case.kind == "gripper fault" and case.op == "activate":
            emulator.raise_fault(case.count)
            gripper.activate()
        elif case.kind == "gripper fault" and case.op == "move":
            emulator.raise_fault(case.count)
            gripper.move(opening, speed_mm_s=speed, force_pct=force)
        elif case.op in ("mid-move", "wait"):
            if case.op == "mid-move":
                gripper.move(opening, speed_mm_s=speed, force_pct=force)
            gripper.clock.sleep(0.05)
            if case.kind == "gripper fault":
                emulator.raise_fault(case.count)
            elif case.count >= BUDGET:
                emulator.go_silent()
            else:
                emulator.lose_requests(case.count)
            gripper.wait_motion(timeout_s=10.0)
        else:
            inject(emulator, case)
            if case.op == "status":
                gripper.status()
            elif case.op == "stop":
                gripper.stop()
            else:
                gripper.move(opening, speed_mm_s=speed, force_pct=force)
                if case.op == "move+wait":
                    gripper.wait_motion(timeout_s=10.0)
    except GripkitError as exc:
        message = str(exc)
        assert "\n" not in message and gripper.name in message, message
        if isinstance(exc, GripperFault):
            assert case.kind == "gripper fault" and exc.code == case.count, message
            assert f"0x{case.count:02X}" in message, message
        else:  # a gripper fault case too may lose its link, on a loaded machine
            assert isinstance(exc, DeviceTimeout) and ("failed after" in message or "did not finish" in message)
        return "reported", refused
    if case.kind == "gripper fault" and case.count in MAJOR:
        raise AssertionError("a latched fault was neither refused nor reported")
    if case.op in ("move", "move+wait", "mid-move"):
        landed = model.command()
        assert landed == command_of(emulator.frames[-1][1]) and landed.rGTO == 1, "the move did not land"
        asked = gripper.limits.clamp_opening(opening)
        assert abs(counts_to_opening_mm(landed.rPR, gripper.calibration, 85.0) - asked) <= COUNT_MM, landed
    return "recovered", refused


def legal(
    gripper: RobotiqGripper, opening: float, speed: float | None, force: float | None
) -> tuple[float, float | None, float | None]:
    """The nearest request `move()` accepts (after one outside the limits was refused)."""
    limits = gripper.limits
    opening = limits.clamp_opening(opening) if math.isfinite(opening) else limits.min_opening_mm
    if speed is not None:
        speed = min(max(speed, gripper.min_speed_mm_s), limits.max_speed_mm_s)
    if force is not None:
        force = min(max(force, 0.0), limits.max_force_pct)
    return opening, speed, force


def inside(gripper: RobotiqGripper, opening: float, speed: float | None, force: float | None) -> bool:
    """Whether `move()` may send this request: inside the limits, and no slower than the model can move."""
    speed = gripper.default_speed_mm_s if speed is None else speed
    force = gripper.default_force_pct if force is None else force
    try:
        gripper.limits.check(opening, speed, force)
    except LimitError:
        return False
    return speed >= gripper.min_speed_mm_s and any_count_inside(gripper.limits)


def any_count_inside(limits: GripperLimits) -> bool:
    """Whether some position count opens the fingers within the limits (not so when they span less than one)."""
    return any(limits.min_opening_mm <= counts_to_opening_mm(c, CALIBRATION, 85.0) <= limits.max_opening_mm
               for c in range(256))


def clean_up(gripper: RobotiqGripper, emulator: TappedEmulator, case: Case) -> None:
    """Back to a healthy, active gripper; a few tries, as an exchange may time out on a loaded machine."""
    emulator.clear_injections()
    if case.kind == "delayed":
        emulator.settle()  # the late requests land and reply now; the next exchange drains the replies
    for attempt in range(5):
        try:
            status = gripper.status()
            if status.fault_major or not status.activated:
                gripper.activate(reset=True)
            return
        except DeviceTimeout:
            if attempt == 4:
                raise


def run_bench(index: int) -> Tally:
    rng = random.Random(SEED * 31 + index)
    clock = SimClock()
    model = GripperModel("2F-85", clock, activation_s=0.1)
    emulator = TappedEmulator(model)
    tally = Tally()
    host, port = emulator.serve_tcp()
    gripper: RobotiqGripper | None = None
    sent: list[bytes] = []
    try:
        for n in range(CASES_PER_BENCH):
            if n % CASES_PER_DRIVER == 0:
                if gripper is not None:
                    gripper.close()
                limits = draw_limits(rng)
                emulator.generation += 1
                tally.limits[emulator.generation] = limits
                gripper = RobotiqGripper.open_tcp(
                    host, port, name=f"bench {index}", limits=limits, clock=clock, timeout_s=TIMEOUT_S,
                    retries=RETRIES,
                )
                gripper.poll_s = POLL_S
                tap_requests(gripper, sent)
                gripper.activate()
            case = draw_case(rng, limits)
            try:
                outcome, refused = run_case(gripper, emulator, model, case)
            except AssertionError as exc:
                raise AssertionError(f"bench {index}, case {n}: {case}: {exc}") from exc
            tally.refused += refused
            tally.outcomes[(case.kind, case.band, outcome)] += 1
            clean_up(gripper, emulator, case)
    finally:
        if gripper is not None:
            gripper.close()
        emulator.stop()
    checked = [frame for _, frame in emulator.frames]
    assert checked == sent, (f"{len(sent)} FC23 requests sent, {len(checked)} checked on the wire: every one sent "
                             "must be checked, and nothing else")
    for generation, frame in emulator.frames:
        command = command_of(frame)
        if command.rGTO:
            assert_inside(command, tally.limits[generation])
        assert command.rATR == 0, "an auto-release was commanded"
    tally.outcomes[("frames checked", "", "")] = len(emulator.frames)
    return tally


def assert_inside(command: Command, limits: GripperLimits) -> None:
    profile = PROFILES["2F-85"]
    opening = counts_to_opening_mm(command.rPR, CALIBRATION, profile.stroke_mm)
    assert limits.min_opening_mm <= opening <= limits.max_opening_mm, f"{command} opens {opening} mm, {limits}"
    assert rsp_to_speed_mm_s(command.rSP, profile) <= limits.max_speed_mm_s + 1e-9, f"{command}, {limits}"
    assert rfr_to_force_pct(command.rFR) <= limits.max_force_pct + 1e-9, f"{command}, {limits}"


def test_the_fault_matrix() -> None:
    with ThreadPoolExecutor(BENCHES) as pool:
        tallies = list(pool.map(run_bench, range(BENCHES)))
    total: Counter = Counter()
    for tally in tallies:
        total.update(tally.outcomes)
    frames = total.pop(("frames checked", "", ""))
    faults = sum(total.values())
    refused = sum(t.refused for t in tallies)
    print(f"\nfault matrix: {faults} faults, {refused} requests outside the limits refused unsent, {frames} command "
          "frames checked on the wire, 0 outside the limits")
    for key in sorted(total):
        print(f"  {key[0]:>16} {key[1]:>7}: {key[2]:<9} {total[key]}")
    assert faults >= 1000
    for (kind, band, outcome), count in total.items():
        if band in ("beyond", "latched"):
            assert outcome == "reported", f"{count} {kind} faults beyond the budget were not reported"
    for kind in KINDS:
        band = "minor" if kind == "gripper fault" else "within"
        assert total[(kind, band, "recovered")] > 0, f"no {kind} fault within the budget was recovered"


def test_the_tcp_link_sends_each_request_at_once_also_after_a_reconnect() -> None:
    """Nagle's algorithm off: with it, a retry after a lost reply waited for the peer's delayed ACK (tens of ms)
    and missed its own reply timeout (the matrix saw one in four double losses fail that way)."""
    import socket

    clock = SimClock()
    with TappedEmulator(GripperModel("2F-85", clock, activation_s=0.1)) as emulator:
        host, port = emulator.serve_tcp()
        with RobotiqGripper.open_tcp(host, port, clock=clock, timeout_s=TIMEOUT_S, retries=0) as gripper:
            for _ in range(2):
                sock = gripper._link.client.socket
                assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
                gripper._link.client.close()  # what the driver does to a faulted link; the next exchange reconnects
                gripper.status()


def test_the_tap_reassembles_frames_split_anywhere_and_skips_garbage() -> None:
    """The matrix's evidence is only as good as its tap: a request cut by the transport at any byte is still
    one frame checked, and bytes that are no frame (a garbled tail, another protocol) do not hide the next."""
    from tests.rtu_frames import build_read_request, build_read_write_request

    exchange = build_read_write_request(9, 2000, 3, 1000, [0x0900, 0x00C8, 0xFF32])
    read = build_read_request(9, 2000, 3, FC_READ_INPUT)
    stream = b"\x00\x17\x99" + exchange + read + exchange
    for cut in range(len(stream) + 1):
        for second in range(cut, len(stream) + 1):
            got, rest = [], b""
            for chunk in (stream[:cut], stream[cut:second], stream[second:]):
                frames, rest = take_frames(rest + chunk)
                got += frames
            assert got == [exchange, read, exchange] and rest == b"", (cut, second)
    assert command_of(exchange) == Command(rACT=1, rGTO=1, rPR=0xC8, rSP=0xFF, rFR=0x32)
