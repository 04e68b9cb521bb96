"""The Robotiq register codec: exhaustive round trips, the manual's reference frames byte for byte, units."""

from __future__ import annotations

import itertools

import pytest

from gripkit.drivers.robotiq import codec
from gripkit.drivers.robotiq.codec import Calibration, Command, FaultClass, Status
from gripkit.errors import LimitError, UsageError
from tests import rtu_frames as rtu

PROFILE_85 = codec.model_profile("2F-85")
PROFILE_140 = codec.model_profile("2F-140")


def frame(text: str) -> bytes:
    return bytes.fromhex(text)


# ------------------------------------------------------------------------------------------ CRC
def test_crc_check_value() -> None:
    assert codec.crc16_modbus(b"123456789") == 0x4B37


def test_crc_is_sent_low_byte_first_and_detects_every_single_bit_flip() -> None:
    good = frame("09 04 07 D0 00 03 B1 CE")
    assert codec.append_crc(good[:-2]) == good
    assert codec.check_crc(good)
    for index, bit in itertools.product(range(len(good)), range(8)):
        broken = bytearray(good)
        broken[index] ^= 1 << bit
        assert not codec.check_crc(bytes(broken))


def test_crc_matches_a_bitwise_reference_for_every_single_byte() -> None:
    for value in range(256):
        crc = 0xFFFF ^ value
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        assert codec.crc16_modbus(bytes([value])) == crc


# ------------------------------------------------------------------------------ command block
@pytest.mark.parametrize("field", ["rPR", "rSP", "rFR"])
def test_every_command_byte_round_trips(field: str) -> None:
    for value in range(256):
        command = Command(rACT=1, rGTO=1, **{field: value})
        assert codec.decode_command(codec.encode_command(command)) == command


def test_every_action_request_bit_combination_round_trips() -> None:
    for bits in itertools.product((0, 1), repeat=4):
        command = Command(*bits, rPR=0x5A, rSP=0xA5, rFR=0x3C)
        assert codec.decode_command(codec.encode_command(command)) == command


def test_every_action_request_byte_decodes_to_its_defined_bits() -> None:
    for byte in range(256):
        command = codec.decode_command([byte << 8, 0, 0])
        assert codec.encode_command(command)[0] >> 8 == byte & 0b0011_1001


def test_command_layout_puts_byte_zero_in_the_high_half() -> None:
    registers = codec.encode_command(Command(rACT=1, rGTO=1, rPR=0x12, rSP=0x34, rFR=0x56))
    assert registers == [0x0900, 0x0012, 0x3456]


def test_command_fields_are_validated() -> None:
    with pytest.raises(ValueError):
        Command(rACT=2)
    with pytest.raises(ValueError):
        Command(rPR=256)


# ------------------------------------------------------------------------------- status block
def test_every_gripper_status_byte_decodes_and_re_encodes() -> None:
    for byte in range(256):
        status = codec.decode_status([byte << 8, 0, 0])
        assert (status.gACT, status.gGTO, status.gSTA, status.gOBJ) == (
            byte & 1,
            byte >> 3 & 1,
            byte >> 4 & 3,
            byte >> 6,
        )
        assert codec.encode_status(status)[0] >> 8 == byte & 0b1111_1001  # bits 1-2 are reserved


def test_every_fault_byte_splits_into_gflt_and_kflt_and_round_trips() -> None:
    for byte in range(256):
        status = codec.decode_status([0, byte << 8, 0])
        assert status.gFLT == byte & 0x0F
        assert status.kFLT == byte >> 4
        assert codec.encode_status(status)[1] >> 8 == byte


@pytest.mark.parametrize("field", ["gPR", "gPO", "gCU"])
def test_every_status_byte_round_trips(field: str) -> None:
    for value in range(256):
        status = Status(gACT=1, gSTA=3, **{field: value})
        assert codec.decode_status(codec.encode_status(status)) == status


def test_current_is_ten_milliamps_per_count() -> None:
    assert Status(gCU=0x10).current_ma == 160.0


def test_short_or_oversized_register_lists_are_rejected() -> None:
    with pytest.raises(ValueError):
        codec.decode_status([0, 0])
    with pytest.raises(ValueError):
        codec.decode_command([0x10000, 0, 0])


# ------------------------------------------------------------------------ the manual's frames
@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (Command(), "09 10 03 E8 00 03 06 00 00 00 00 00 00 73 30"),
        (Command(rACT=1), "09 10 03 E8 00 03 06 01 00 00 00 00 00 72 E1"),
        (Command(rACT=1, rGTO=1, rPR=255, rSP=255, rFR=255), "09 10 03 E8 00 03 06 09 00 00 FF FF FF 42 29"),
        (Command(rACT=1, rGTO=1, rPR=0, rSP=255, rFR=255), "09 10 03 E8 00 03 06 09 00 00 00 FF FF 72 19"),
    ],
)
def test_fc16_reference_requests(command: Command, expected: str) -> None:
    built = rtu.build_write_request(9, codec.COMMAND_ADDRESS, codec.encode_command(command))
    assert built == frame(expected)
    slave_id, address, values = rtu.parse_write_request(frame(expected))
    assert (slave_id, address, codec.decode_command(values)) == (9, 1000, command)


def test_fc16_reference_reply() -> None:
    assert rtu.build_write_response(9, 1000, 3) == frame("09 10 03 E8 00 03 01 30")
    assert rtu.parse_write_response(frame("09 10 03 E8 00 03 01 30")) == (9, 1000, 3)


@pytest.mark.parametrize(
    ("function_code", "expected"),
    [(codec.FC_READ_INPUT, "09 04 07 D0 00 03 B1 CE"), (codec.FC_READ_HOLDING, "09 03 07 D0 00 03 04 0E")],
)
def test_read_reference_requests(function_code: int, expected: str) -> None:
    assert rtu.build_read_request(9, 2000, 3, function_code) == frame(expected)
    assert rtu.parse_read_request(frame(expected)) == (9, function_code, 2000, 3)


@pytest.mark.parametrize(
    ("reply", "expected"),
    [
        ("09 04 06 B9 00 00 FF BD 00 5C 9A", Status(gACT=1, gGTO=1, gSTA=3, gOBJ=2, gPR=255, gPO=189)),
        ("09 04 06 F9 00 00 00 0D 00 17 AA", Status(gACT=1, gGTO=1, gSTA=3, gOBJ=3, gPO=13)),
        ("09 04 06 39 00 00 00 BB 10 71 06", Status(gACT=1, gGTO=1, gSTA=3, gOBJ=0, gPO=187, gCU=0x10)),
    ],
)
def test_reference_status_replies(reply: str, expected: Status) -> None:
    slave_id, registers = rtu.parse_read_response(frame(reply))
    assert slave_id == 9
    assert codec.decode_status(registers) == expected
    assert rtu.build_read_response(9, codec.encode_status(expected)) == frame(reply)


def test_fc23_request_and_reply_round_trip() -> None:
    values = codec.encode_command(Command(rACT=1, rGTO=1, rPR=0x80, rSP=0x40, rFR=0x20))
    request = rtu.build_read_write_request(9, 2000, 3, 1000, values)
    assert request[:2] == bytes([9, 0x17]) and len(request) == 19  # the 19 bytes of the timing budget
    assert rtu.parse_read_write_request(request) == (9, 2000, 3, 1000, values)
    reply = rtu.build_read_response(9, [0xB900, 0x0080, 0x7F00], codec.FC_READ_WRITE)
    assert len(reply) == 11
    assert rtu.parse_read_response(reply, codec.FC_READ_WRITE) == (9, [0xB900, 0x0080, 0x7F00])


def test_parsers_reject_bad_crc_wrong_function_and_bad_counts() -> None:
    good = frame("09 04 06 B9 00 00 FF BD 00 5C 9A")
    with pytest.raises(rtu.FrameError):
        rtu.parse_read_response(good[:-1] + b"\x00")
    with pytest.raises(rtu.FrameError):
        rtu.parse_read_response(good, codec.FC_READ_HOLDING)
    with pytest.raises(rtu.FrameError):
        rtu.parse_read_response(codec.append_crc(frame("09 04 05 B9 00 00 FF BD 00")))
    with pytest.raises(rtu.FrameError):
        rtu.parse_write_request(codec.append_crc(frame("09 10 03 E8 00 03 04 00 00 00 00 00 00")))
    with pytest.raises(rtu.FrameError):
        rtu.parse_read_request(frame("09 10 03 E8 00 03 01 30"))


# ----------------------------------------------------------------------------------- faults
def test_fault_table_classes_and_texts() -> None:
    assert codec.fault_class(0x00) is FaultClass.NONE
    assert {codec.fault_class(c) for c in (0x05, 0x07)} == {FaultClass.WARNING}
    assert {codec.fault_class(c) for c in (0x08, 0x09)} == {FaultClass.MINOR}
    assert {codec.fault_class(c) for c in range(0x0A, 0x10)} == {FaultClass.MAJOR}
    assert codec.fault_text(0x0E) == "overcurrent"
    assert codec.controller_fault_text(0x0C) == "emergency stop"


def test_unknown_fault_codes_are_major_and_say_so() -> None:
    for code in (0x01, 0x02, 0x03, 0x04, 0x06):
        assert codec.is_major_fault(code)
        assert f"0x{code:02X}" in codec.fault_text(code)


# ------------------------------------------------------------------------------------ units
def test_profiles_carry_the_manual_figures() -> None:
    assert (PROFILE_85.stroke_mm, PROFILE_85.min_speed_mm_s, PROFILE_85.max_speed_mm_s) == (85, 20, 150)
    assert (PROFILE_85.min_force_n, PROFILE_85.max_force_n) == (20, 235)
    assert (PROFILE_140.stroke_mm, PROFILE_140.min_speed_mm_s, PROFILE_140.max_speed_mm_s) == (140, 30, 250)
    assert (PROFILE_140.min_force_n, PROFILE_140.max_force_n) == (10, 125)
    assert codec.model_profile("2f-85") is PROFILE_85
    with pytest.raises(UsageError, match="2F-85"):
        codec.model_profile("3F")


def test_counts_and_millimetres_are_inverse_over_the_calibrated_band() -> None:
    calibration = Calibration(3, 230)
    assert codec.counts_to_opening_mm(3, calibration, 85.0) == 85.0
    assert codec.counts_to_opening_mm(230, calibration, 85.0) == 0.0
    assert codec.counts_to_opening_mm(255, calibration, 85.0) == 0.0  # clamped, never negative
    for counts in range(3, 231):
        opening = codec.counts_to_opening_mm(counts, calibration, 85.0)
        assert codec.opening_mm_to_counts(opening, calibration, 85.0) == counts
    assert 0.36 < 85.0 / (230 - 3) < 0.38  # the documented resolution


def test_opening_outside_the_stroke_is_refused() -> None:
    with pytest.raises(LimitError):
        codec.opening_mm_to_counts(85.5, Calibration(3, 230), 85.0)
    with pytest.raises(LimitError):
        codec.opening_mm_to_counts(float("nan"), Calibration(3, 230), 85.0)


def test_calibration_must_be_an_increasing_band_of_bytes() -> None:
    with pytest.raises(UsageError):
        Calibration(230, 3)
    with pytest.raises(UsageError):
        Calibration(0, 256)


@pytest.mark.parametrize("profile", [PROFILE_85, PROFILE_140])
def test_speed_bytes_round_trip_and_never_exceed_the_request(profile: codec.ModelProfile) -> None:
    for rsp in range(256):
        assert codec.speed_mm_s_to_rsp(codec.rsp_to_speed_mm_s(rsp, profile), profile) == rsp
    for tenth in range(int(profile.min_speed_mm_s * 10), int(profile.max_speed_mm_s * 10) + 1):
        speed = tenth / 10
        assert codec.rsp_to_speed_mm_s(codec.speed_mm_s_to_rsp(speed, profile), profile) <= speed + 1e-9
    assert codec.rsp_to_speed_mm_s(0, profile) == profile.min_speed_mm_s  # 0 is the minimum, not zero
    with pytest.raises(LimitError):
        codec.speed_mm_s_to_rsp(profile.min_speed_mm_s - 1, profile)
    with pytest.raises(LimitError):
        codec.speed_mm_s_to_rsp(profile.max_speed_mm_s + 1, profile)


def test_force_bytes_round_trip_and_never_exceed_the_request() -> None:
    for rfr in range(256):
        assert codec.force_pct_to_rfr(codec.rfr_to_force_pct(rfr)) == rfr
    for tenth in range(0, 1001):
        assert codec.rfr_to_force_pct(codec.force_pct_to_rfr(tenth / 10)) <= tenth / 10 + 1e-9
    assert codec.rfr_to_force_n(0, PROFILE_85) == 20.0
    assert codec.rfr_to_force_n(255, PROFILE_85) == 235.0
    with pytest.raises(LimitError):
        codec.force_pct_to_rfr(100.5)
