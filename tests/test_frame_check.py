"""The frame check: a dead, blinded, stalled or moved sensor is its own finding, never contact; real and simulated
contact reads CONTACT and real and simulated frames with nothing pressed NO_CONTACT.

Simulated frames come from the simulated sensor with every camera effect on (noise, MJPEG), at the material
presets' grasp widths; real ones from the LeTac-MPC sample (skipped where it is absent), whose no-contact
reference is the median of its `empty` frames (the sample has no reference frames of its own).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.dataset.frame_check import CONTACT_MIN_PX, FrameChecker, FrameFinding, check_frame, classify_frame
from gripkit.dataset.protocol import load_materials
from gripkit.errors import UsageError
from gripkit.sim.catalog import load_catalog
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.world import World

GRASPED = {"wood": "wood_block", "gel": "gel_block", "hard_rubber": "hard_rubber_block"}
"""Materials whose simulated imprint is visible at the preset's grasp width (the foam's is not yet)."""


def sensor_frames(object_name: str, opening_mm: float, *, frames: int = 3) -> tuple[np.ndarray, list[np.ndarray]]:
    """A 10-frame no-contact reference (fingers at 60 mm) and `frames` consecutive frames at `opening_mm`."""
    clock = SimClock()
    world = World(load_catalog().get(object_name), clock)
    opening = [60.0]
    for agent in (1, 2):
        world.attach_opening(agent, lambda _t: opening[0])
    sensor = SimTactileSensor("SIM1-0001", world, 1, clock)
    sensor.start()
    try:
        reference = sensor.capture_reference(10)
        opening[0] = opening_mm
        clock.advance(1.0)
        shots = []
        for _ in range(frames):
            clock.advance(0.1)
            shots.append(sensor.read_latest().image)
        return reference, shots
    finally:
        sensor.close()


@pytest.fixture(scope="module")
def grasped() -> dict[str, tuple[np.ndarray, list[np.ndarray]]]:
    presets = load_materials()
    return {m: sensor_frames(name, presets[m].initial_width_mm) for m, name in GRASPED.items()}


@pytest.fixture(scope="module")
def nothing() -> tuple[np.ndarray, list[np.ndarray]]:
    """The fingers closed to 30 mm on nothing: the `empty` routine's frames."""
    return sensor_frames("empty", 30.0, frames=4)


def moved(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    shift = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(image, shift, image.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)


# ---- simulated sensor -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("material", sorted(GRASPED))
def test_a_simulated_grasp_reads_contact_on_every_frame(grasped, material: str) -> None:
    reference, frames = grasped[material]
    previous = None
    for frame in frames:
        found = check_frame(reference, frame, previous)
        assert found.finding is FrameFinding.CONTACT, (material, found)
        assert found.changed_px >= 5 * CONTACT_MIN_PX
        previous = frame


def test_simulated_frames_with_nothing_pressed_read_no_contact(nothing) -> None:
    reference, frames = nothing
    for previous, frame in zip([None, *frames], frames, strict=False):
        found = check_frame(reference, frame, previous)
        assert found.finding is FrameFinding.NO_CONTACT, found
        assert found.changed_px < CONTACT_MIN_PX // 4


@pytest.mark.parametrize("material", ["wood", "nothing"])
def test_a_black_dim_or_partly_dead_frame_is_dark(grasped, nothing, material: str) -> None:
    reference, (frame, *_) = grasped[material] if material != "nothing" else nothing
    half_dead = frame.copy()
    half_dead[120:] = 0
    patch = frame.copy()
    patch[80:160, 100:200] = 0  # a black patch the size of an imprint: the old check called it contact
    noisy_black = np.random.default_rng(0).integers(0, 20, frame.shape).astype(np.uint8)
    for name, image in {"black": np.zeros_like(frame), "dimmed to 30 %": (frame * 0.3).astype(np.uint8),
                        "noisy black": noisy_black, "half dead": half_dead, "black patch": patch}.items():
        found = check_frame(reference, image)
        assert found.finding is FrameFinding.DARK, (name, found)
        assert "dark frame" in found.describe()


def test_a_washed_out_or_blank_frame_is_saturated(grasped) -> None:
    reference, (frame, *_) = grasped["wood"]
    overexposed = np.clip(frame.astype(np.float32) * 3, 0, 255).astype(np.uint8)
    for name, image in {"white": np.full_like(frame, 255), "overexposed": overexposed,
                        "blank grey": np.full_like(frame, 140)}.items():
        assert classify_frame(reference, image) is FrameFinding.SATURATED, name


def test_a_frame_identical_to_the_one_before_is_frozen_but_live_frames_are_not(grasped, nothing) -> None:
    for reference, frames in (grasped["wood"], nothing):
        assert classify_frame(reference, frames[1], frames[0].copy()) is not FrameFinding.FROZEN  # noise moves it
        assert classify_frame(reference, frames[1], frames[1].copy()) is FrameFinding.FROZEN
        nearly = frames[1].copy()
        nearly[::40, ::40] ^= 3  # a few pixels off by a level or two
        assert classify_frame(reference, frames[1], nearly) is FrameFinding.FROZEN


@pytest.mark.parametrize("offset", [(2, 0), (0, 3), (-5, 4), (12, 0), (0, -20), (40, 10)])
def test_a_moved_view_with_nothing_pressed_is_shifted(nothing, offset: tuple[int, int]) -> None:
    """Even a 2 px move changes thousands of pixels at the markers' edges: the old check read contact."""
    reference, (frame, *_) = nothing
    found = check_frame(reference, moved(frame, *offset))
    assert found.finding is FrameFinding.SHIFTED, found
    assert found.changed_px >= CONTACT_MIN_PX
    assert found.shift_px == pytest.approx(offset, abs=max(1.0, 0.1 * max(map(abs, offset))))


@pytest.mark.parametrize("offset", [(12, 0), (0, 20), (-40, 0)])
def test_a_grasp_seen_through_a_moved_view_is_shifted(grasped, offset: tuple[int, int]) -> None:
    reference, (frame, *_) = grasped["hard_rubber"]
    found = check_frame(reference, moved(frame, *offset))
    assert found.finding is FrameFinding.SHIFTED, found
    assert "moved by" in found.describe()


def test_a_small_move_keeps_a_real_imprint_as_contact(grasped) -> None:
    """Moved back by the measured offset, a contact frame still shows its imprint: it stays contact."""
    reference, (frame, *_) = grasped["wood"]
    assert classify_frame(reference, moved(frame, 0, 3)) is FrameFinding.CONTACT


def test_a_dimmer_or_brighter_light_is_not_contact(nothing) -> None:
    reference, (frame, *_) = nothing
    for gain in (0.9, 1.1):
        image = np.clip(frame.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        assert classify_frame(reference, image) is FrameFinding.NO_CONTACT, gain


def test_a_prepared_checker_agrees_with_the_function_and_any_frame_size_is_read(grasped) -> None:
    reference, (frame, second, _) = grasped["gel"]
    checker = FrameChecker(reference.astype(np.float64))  # a reference averaged over frames
    assert checker.check(second, frame) == check_frame(reference, second, frame)
    small = cv2.resize(second, (224, 224), interpolation=cv2.INTER_AREA)
    assert classify_frame(cv2.resize(reference, (224, 224)), small) is FrameFinding.CONTACT


@pytest.mark.parametrize("bad", [np.zeros((240, 320)), np.zeros((240, 320, 4), np.uint8), "frame", None])
def test_what_is_not_an_rgb_frame_is_a_usage_error(nothing, bad) -> None:
    reference, (frame, *_) = nothing
    with pytest.raises(UsageError, match="must be an RGB image"):
        classify_frame(reference, bad)
    with pytest.raises(UsageError, match="previous must be a frame like this one"):
        classify_frame(reference, frame, frame[:100])


# ---- real GelSight frames ---------------------------------------------------------------------------------------
def _rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def _folder_frames(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.jpg"), key=lambda p: int(re.search(r"frame(\d+)", p.name).group(1)))


@pytest.fixture(scope="module")
def letac(request) -> tuple[Path, np.ndarray, list[np.ndarray]]:
    sample = request.getfixturevalue("letac_sample")
    empty = [_rgb(p) for p in sorted((sample / "empty").glob("*/*.jpg"))]
    return sample, np.median(np.stack(empty), axis=0).astype(np.uint8), empty


@pytest.fixture(scope="module")
def letac_sample():  # module scope for the fixture above (conftest's is per test)
    from tests.conftest import LETAC_SAMPLE

    if not LETAC_SAMPLE.is_dir():
        pytest.skip("../shared/data/letac-sample is not present")
    return LETAC_SAMPLE


def test_real_frames_with_nothing_pressed_read_no_contact(letac) -> None:
    sample, reference, empty = letac
    assert len(empty) == 30
    for previous, frame in zip([None, *empty], empty, strict=False):
        assert classify_frame(reference, frame, previous) is FrameFinding.NO_CONTACT
    first_trial = _rgb(_folder_frames(sorted((sample / "empty").iterdir())[0])[0])
    for frame in empty:  # against one frame instead of the median: a reference as a collection takes it
        assert classify_frame(first_trial, frame) is FrameFinding.NO_CONTACT


def test_real_grasps_read_contact(letac) -> None:
    """Every frame of each trial's first folder (the grasp, before the gripper has opened far) reads CONTACT;
    later frames may have lost the imprint (one trial of soft rubber shows nothing 0.6 mm before its label), but
    none reads as a fault."""
    sample, reference, _ = letac
    grasps, live = 0, 0
    for folder in sorted(p for p in sample.glob("*/tr_*") if p.parent.name != "empty"):
        frames = _folder_frames(folder)
        images = [_rgb(p) for p in frames]
        for position, (path, image) in enumerate(zip(frames, images, strict=True)):
            found = check_frame(reference, image, images[position - 1] if position else None)
            assert found.finding in (FrameFinding.CONTACT, FrameFinding.NO_CONTACT), (path, found)  # never a fault
            if "_dp_1_" in folder.name:
                assert found.finding is FrameFinding.CONTACT, (path, found)
                grasps += 1
            live += 1
    assert grasps == 210 and live == 480


def test_real_frames_moved_or_blacked_out_are_faults(letac) -> None:
    sample, reference, empty = letac
    grasp = _rgb(_folder_frames(next(iter(sorted((sample / "hard_rubber").glob("tr_1_dp_1_*")))))[0])
    for frame in (empty[0], grasp):
        assert classify_frame(reference, np.zeros_like(frame)) is FrameFinding.DARK
        assert classify_frame(reference, np.full_like(frame, 255)) is FrameFinding.SATURATED
        assert classify_frame(reference, frame, frame.copy()) is FrameFinding.FROZEN
        assert classify_frame(reference, moved(frame, 0, 16)) is FrameFinding.SHIFTED
