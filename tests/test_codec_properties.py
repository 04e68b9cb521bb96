"""Property-based tests of the Robotiq codec and of the driver's choice of position count (hypothesis).

The exhaustive tests in test_robotiq_codec.py check the manual's reference frames; these check the rules for
any input: every command and status survives a round trip, the CRC catches every single-bit error, any byte
string given to a frame parser is either a frame or refused with a `GripkitError` (never another exception),
and no opening the driver accepts is sent as a count outside the limits.
Derandomized with bounded example counts, so the suite stays fast and the same on every run.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gripkit.drivers import robotiq_codec as codec
from gripkit.drivers.base import GripperLimits
from gripkit.drivers.robotiq_codec import Calibration, Command, Status
from gripkit.errors import GripkitError
from tests import rtu_frames as rtu

FAST = settings(derandomize=True, max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

bits = st.integers(0, 1)
bytes_ = st.integers(0, 255)
registers = st.integers(0, 0xFFFF)
commands = st.builds(Command, rACT=bits, rGTO=bits, rATR=bits, rARD=bits, rPR=bytes_, rSP=bytes_, rFR=bytes_)
statuses = st.builds(
    Status, gACT=bits, gGTO=bits, gSTA=st.integers(0, 3), gOBJ=st.integers(0, 3), gFLT=st.integers(0, 15),
    kFLT=st.integers(0, 15), gPR=bytes_, gPO=bytes_, gCU=bytes_,
)
PARSERS = (
    rtu.parse_write_request,
    rtu.parse_write_response,
    rtu.parse_read_request,
    rtu.parse_read_response,
    lambda frame: rtu.parse_read_response(frame, codec.FC_READ_WRITE),
    rtu.parse_read_write_request,
)


@FAST
@given(commands)
def test_a_command_survives_the_round_trip(command: Command) -> None:
    assert codec.decode_command(codec.encode_command(command)) == command


@FAST
@given(statuses)
def test_a_status_survives_the_round_trip(status: Status) -> None:
    assert codec.decode_status(codec.encode_status(status)) == status


@FAST
@given(st.lists(registers, min_size=3, max_size=3))
def test_any_three_status_registers_decode_and_reencode_without_the_reserved_bits(raw: list[int]) -> None:
    assert codec.encode_status(codec.decode_status(raw)) == [raw[0] & 0xF900, raw[1], raw[2]]


@FAST
@given(st.binary(min_size=2, max_size=64), st.data())
def test_the_crc_catches_every_single_bit_error(body: bytes, data: st.DataObject) -> None:
    frame = codec.append_crc(body)
    assert codec.check_crc(frame)
    bit = data.draw(st.integers(0, 8 * len(frame) - 1))
    flipped = bytearray(frame)
    flipped[bit // 8] ^= 1 << (bit % 8)
    assert not codec.check_crc(bytes(flipped))


@FAST
@given(st.integers(1, 247), commands, statuses)
def test_frames_built_are_frames_parsed(slave_id: int, command: Command, status: Status) -> None:
    values = codec.encode_command(command)
    request = rtu.build_read_write_request(slave_id, codec.STATUS_ADDRESS, 3, codec.COMMAND_ADDRESS, values)
    assert rtu.parse_read_write_request(request) == (slave_id, codec.STATUS_ADDRESS, 3, codec.COMMAND_ADDRESS,
                                                       values)
    reply = rtu.build_read_response(slave_id, codec.encode_status(status), codec.FC_READ_WRITE)
    got_id, got = rtu.parse_read_response(reply, codec.FC_READ_WRITE)
    assert got_id == slave_id and codec.decode_status(got) == status
    write = rtu.build_write_request(slave_id, codec.COMMAND_ADDRESS, values)
    assert rtu.parse_write_request(write) == (slave_id, codec.COMMAND_ADDRESS, values)


def _frame_like() -> st.SearchStrategy[bytes]:
    """Byte strings near frames: raw bytes, and raw bytes with a valid CRC (they get past the first check)."""
    raw = st.binary(max_size=40)
    return st.one_of(raw, raw.map(codec.append_crc), st.builds(
        lambda head, body: codec.append_crc(bytes(head) + body),
        st.tuples(st.integers(0, 255), st.sampled_from([3, 4, 16, 23, 0x84, 0x97])), st.binary(max_size=30),
    ))


@settings(derandomize=True, max_examples=1500, deadline=None)
@given(_frame_like())
def test_any_byte_string_is_a_frame_or_refused_with_a_gripkit_error(data: bytes) -> None:
    for parse in PARSERS:
        try:
            parse(data)
        except GripkitError as exc:
            assert "\n" not in str(exc)


limits_strategy = st.builds(
    lambda low, width, speed, force: GripperLimits(low, min(85.0, low + width), speed, force),
    st.floats(0.0, 84.0), st.floats(0.01, 85.0), st.floats(20.0, 150.0), st.floats(0.5, 100.0),
).filter(lambda limits: limits.min_opening_mm < limits.max_opening_mm)


@FAST
@given(limits_strategy, st.floats(0.0, 1.0), st.sampled_from([(3, 230), (6, 221), (0, 255), (40, 60)]))
def test_an_accepted_opening_is_sent_as_a_count_inside_the_limits(
    limits: GripperLimits, where: float, ends: tuple[int, int]
) -> None:
    calibration = Calibration(*ends)
    opening = limits.min_opening_mm + where * (limits.max_opening_mm - limits.min_opening_mm)
    counts = codec.position_request(opening, calibration, 85.0, limits)
    if counts is None:  # limits narrower than one count: none of the counts around them lies inside
        assert all(not limits.min_opening_mm <= codec.counts_to_opening_mm(c, calibration, 85.0)
                   <= limits.max_opening_mm for c in range(256))
        return
    sent = codec.counts_to_opening_mm(counts, calibration, 85.0)
    assert limits.min_opening_mm <= sent <= limits.max_opening_mm
    step = 85.0 / (ends[1] - ends[0])
    assert abs(sent - opening) <= step + 1e-9 or math.isclose(sent, opening)
