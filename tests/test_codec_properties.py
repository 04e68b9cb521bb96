"""Property-based tests of the driver's own codec (`gripkit.drivers.robotiq.codec`, hypothesis).

The exhaustive tests in test_robotiq_codec.py check the manual's reference frames; these check the codec's rules
for any input: every command and status survives a round trip and any register values decode into fields in
range, the CRC catches every single-bit error, speeds and forces are never rounded up, openings and counts
convert within half a count, a calibration is accepted exactly when both its ends lie in the model's band, and no
opening the driver accepts is sent as a count outside the limits. Nothing here goes through a test helper.
Derandomized with bounded example counts, so the suite stays fast and the same on every run.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gripkit.drivers.base import GripperLimits
from gripkit.drivers.robotiq import codec
from gripkit.drivers.robotiq.codec import PROFILES, Calibration, Command, FaultClass, Status

FAST = settings(derandomize=True, max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

bits = st.integers(0, 1)
bytes_ = st.integers(0, 255)
registers = st.integers(0, 0xFFFF)
commands = st.builds(Command, rACT=bits, rGTO=bits, rATR=bits, rARD=bits, rPR=bytes_, rSP=bytes_, rFR=bytes_)
statuses = st.builds(
    Status, gACT=bits, gGTO=bits, gSTA=st.integers(0, 3), gOBJ=st.integers(0, 3), gFLT=st.integers(0, 15),
    kFLT=st.integers(0, 15), gPR=bytes_, gPO=bytes_, gCU=bytes_,
)
profiles = st.sampled_from(sorted(PROFILES.values(), key=lambda p: p.model))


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
@given(st.lists(registers, min_size=3, max_size=3))
def test_any_three_command_registers_decode_to_a_command_the_gripper_would_read(raw: list[int]) -> None:
    """The gripper ignores the reserved bits and bytes; so does the codec, and nothing else is lost."""
    assert codec.encode_command(codec.decode_command(raw)) == [raw[0] & 0x3900, raw[1] & 0xFF, raw[2]]


@FAST
@given(st.binary(max_size=64))
def test_any_bytes_are_checked_without_error_and_only_a_frame_ending_in_its_crc_passes(data: bytes) -> None:
    assert codec.check_crc(data) is (len(data) >= 4 and codec.append_crc(data[:-2]) == data)


@FAST
@given(profiles, st.floats(0.0, 1.0))
def test_a_speed_is_never_sent_faster_than_asked_and_at_most_one_step_slower(profile, where: float) -> None:
    speed = profile.min_speed_mm_s + where * (profile.max_speed_mm_s - profile.min_speed_mm_s)
    sent = codec.rsp_to_speed_mm_s(codec.speed_mm_s_to_rsp(speed, profile), profile)
    step = (profile.max_speed_mm_s - profile.min_speed_mm_s) / 255
    assert speed - step - 1e-9 <= sent <= speed + 1e-9


@FAST
@given(st.floats(0.0, 100.0))
def test_a_force_is_never_sent_harder_than_asked_and_at_most_one_step_softer(force: float) -> None:
    sent = codec.rfr_to_force_pct(codec.force_pct_to_rfr(force))
    assert force - 100 / 255 - 1e-9 <= sent <= force + 1e-9


@st.composite
def plausible(draw: st.DrawFn, profile: codec.ModelProfile | None = None) -> tuple[codec.ModelProfile, Calibration]:
    profile = profile or draw(profiles)
    return profile, Calibration(draw(st.integers(*profile.open_band)), draw(st.integers(*profile.closed_band)))


@FAST
@given(plausible(), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_openings_and_counts_convert_within_half_a_count_and_in_order(case, a: float, b: float) -> None:
    profile, calibration = case
    stroke = profile.stroke_mm
    step = stroke / (calibration.counts_closed - calibration.counts_open)
    wider, narrower = max(a, b) * stroke, min(a, b) * stroke
    counts = codec.opening_mm_to_counts(wider, calibration, stroke)
    assert abs(codec.counts_to_opening_mm(counts, calibration, stroke) - wider) <= step / 2 + 1e-9
    assert counts <= codec.opening_mm_to_counts(narrower, calibration, stroke), "more open is fewer counts"


@FAST
@given(profiles, st.integers(0, 254), st.integers(1, 255))
def test_a_calibration_is_accepted_exactly_when_both_ends_lie_in_the_models_band(profile, low: int, span: int) -> None:
    calibration = Calibration(low, min(255, low + span))
    (open_low, open_high), (closed_low, closed_high) = profile.open_band, profile.closed_band
    inside = open_low <= calibration.counts_open <= open_high and closed_low <= calibration.counts_closed <= closed_high
    problem = codec.implausible_calibration(calibration, profile)
    assert (problem is None) is inside
    if problem is not None:
        assert f"{calibration.counts_open} counts open and {calibration.counts_closed} closed" in problem


@FAST
@given(st.integers(0, 15))
def test_every_fault_code_has_a_text_and_an_unknown_one_is_major(code: int) -> None:
    assert codec.fault_text(code)
    known = code in (0x00, 0x05, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F)
    assert known or codec.fault_class(code) is FaultClass.MAJOR
    assert codec.is_major_fault(code) is (codec.fault_class(code) is FaultClass.MAJOR)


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
