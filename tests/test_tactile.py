"""Synthetic GelSight Mini frames: contact shows, sensors differ, markers move, ground truth agrees with the image."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.errors import DataError, UsageError
from gripkit.sim.catalog import get_object
from gripkit.sim.snapshot import render_snapshot, write_snapshot
from gripkit.sim.tactile import RenderEffects, TactileRenderer
from gripkit.sim.world import LIFT_AFTER_S, ContactState, World

CLEAN = RenderEffects.none()


def held_contact(name: str, closure_mm: float, agent: int = 1) -> ContactState:
    """One agent's settled contact with both grippers `closure_mm` inside the object's width: lifted off its
    support (the world lifts once the grip has carried the weight for LIFT_AFTER_S) and held."""
    obj = get_object(name)
    world = World(obj, SimClock())
    for a in (1, 2):
        world.attach_opening(a, lambda _t: obj.width_mm - closure_mm)
    return world.state(LIFT_AFTER_S + 1.0).agent(agent)


def change(image: np.ndarray, reference: np.ndarray) -> float:
    return float(np.abs(image.astype(np.float64) - reference).mean())


def marker_centroids(image_rgb: np.ndarray) -> np.ndarray:
    """Centres of the dark marker dots (blobs darker than their surroundings), as (x, y) rows."""
    gray = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    surroundings = cv2.GaussianBlur(gray, (0, 0), 8)
    mask = (gray < surroundings - 12).astype(np.uint8)
    _, _, stats, centres = cv2.connectedComponentsWithStats(mask)
    areas = stats[1:, cv2.CC_STAT_AREA]
    typical = np.median(areas[areas >= 4])
    return centres[1:][(areas >= 0.4 * typical) & (areas <= 2.5 * typical)]  # dots, not shaded edges


def nearest_distances(points: np.ndarray) -> np.ndarray:
    distances = np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(distances, np.inf)
    return distances.min(axis=1)


def test_frame_shape_and_reference_look() -> None:
    renderer = TactileRenderer("SIM1-0001")
    reference = renderer.reference_image()
    assert reference.shape == (240, 320, 3) and reference.dtype == np.uint8
    mean = reference.reshape(-1, 3).mean(axis=0)
    assert np.all(np.abs(mean - (72, 105, 112)) < 0.2 * np.array((72, 105, 112)))  # teal, within sensor gains
    corners = np.concatenate([reference[:20, :20], reference[:20, -20:], reference[-20:, :20], reference[-20:, -20:]])
    centre = reference[100:140, 140:180]
    assert corners.mean() < centre.mean()  # darker corners
    centres = marker_centroids(reference)
    assert len(centres) == 63
    assert np.median(nearest_distances(centres)) == pytest.approx(33, abs=1.5)
    first = centres[np.argmin(centres.sum(axis=1))]
    assert first == pytest.approx((25, 19), abs=3)
    small = TactileRenderer("SIM1-0001", frame_size=(160, 120)).reference_image()
    assert small.shape == (120, 160, 3)
    with pytest.raises(UsageError, match="frame size"):
        TactileRenderer("SIM1-0001", frame_size=(10, 10))


def test_two_sensors_differ_and_one_sensor_repeats_itself() -> None:
    one, two = TactileRenderer("SIM1-0001", effects=CLEAN), TactileRenderer("SIM2-0002", effects=CLEAN)
    assert change(one.reference_image(), two.reference_image()) > 5
    contact = held_contact("hard_rubber_block", 1.0)
    obj = get_object("hard_rubber_block")
    assert change(one.render(contact, obj, 20).image, two.render(contact, obj, 20).image) > 5
    again = TactileRenderer("SIM1-0001", effects=CLEAN)
    assert np.array_equal(again.render(contact, obj, 20).image, one.render(contact, obj, 20).image)
    reseeded = TactileRenderer("SIM1-0001", effects=CLEAN, seed=7)
    assert not np.array_equal(reseeded.reference_image(), one.reference_image())


@pytest.mark.parametrize("name", ["wood_block", "hard_rubber_block", "pvc_pipe", "pepperoni_stick",
                                  "coffee_bean_bag", "banana"])
def test_contact_changes_the_frame_where_it_touches(name: str) -> None:
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    reference = renderer.reference_image()
    contact = held_contact(name, 1.5)
    assert contact.in_contact
    frame = renderer.render(contact, get_object(name), 20)
    assert change(frame.image, reference) > 2.0
    diff = np.abs(frame.image.astype(np.float64) - reference).mean(axis=2)
    mask = frame.contact_mask
    assert mask.any() and (~mask).any() or mask.all()
    if not mask.all():
        assert diff[mask].mean() > diff[~mask].mean()


def test_no_contact_frame_matches_the_reference_within_noise() -> None:
    renderer = TactileRenderer("SIM1-0001")  # default effects: noise and JPEG on
    reference = renderer.reference_image().astype(np.float64)
    no_contact = held_contact("wood_block", -3.0)  # fingers 3 mm clear of the block
    assert not no_contact.in_contact
    for index in (30, 31, 32):
        frame = renderer.render(no_contact, get_object("wood_block"), index)
        diff = frame.image - reference
        assert abs(diff.mean()) < 0.5
        assert diff.std() < 2 * renderer.effects.noise_sigma + 0.5
        assert not frame.contact_mask.any() and not frame.indentation_mm.any()
        assert not frame.marker_displacement_px.any()
    assert not np.array_equal(renderer.render(no_contact, None, 40).image,
                              renderer.render(no_contact, None, 41).image)  # noise changes frame to frame


def test_dark_first_frames_are_switchable() -> None:
    contact = held_contact("wood_block", -3.0)
    dark = TactileRenderer("SIM1-0001", effects=RenderEffects(dark_frames=8))
    frames = [dark.render(contact, None, k).image.mean() for k in (0, 4, 8, 20)]
    assert frames[0] < 0.3 * frames[3] and frames[0] < frames[1] < frames[2]
    assert frames[2] == pytest.approx(frames[3], abs=1.0)
    clean = TactileRenderer("SIM1-0001", effects=CLEAN)
    assert clean.render(contact, None, 0).image.mean() == pytest.approx(clean.reference_image().mean(), abs=0.01)


def test_jpeg_effect_changes_pixels_but_not_the_picture() -> None:
    contact = held_contact("pvc_pipe", 1.0)
    obj = get_object("pvc_pipe")
    raw = TactileRenderer("SIM1-0001", effects=CLEAN).render(contact, obj, 20).image
    jpeg = TactileRenderer("SIM1-0001", effects=RenderEffects(noise_sigma=0, dark_frames=0, jpeg_quality=60))
    compressed = jpeg.render(contact, obj, 20).image
    assert 0.2 < change(compressed, raw) < 4.0


def test_markers_move_with_shear() -> None:
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    obj = get_object("hard_rubber_block")
    contact = held_contact("hard_rubber_block", 1.0)
    still = renderer.render(replace(contact, shear_mm=0.0), obj, 20)
    sheared = renderer.render(replace(contact, shear_mm=0.4), obj, 20)
    expected_px = 0.4 / (renderer.gel.pad_height_mm / 240)
    before, after = marker_centroids(still.image), marker_centroids(sheared.image)
    assert len(before) == len(after) == 63
    nearest = np.linalg.norm(before[:, None, :] - after[None, :, :], axis=-1).argmin(axis=1)
    shift = after[nearest] - before  # markers move less than half their pitch: the nearest dot is the same
    in_contact = before[:, 1] > 120  # the block's face covers the lower part of the pad
    outside = before[:, 1] < 30
    assert shift[in_contact, 1].mean() == pytest.approx(expected_px, rel=0.25)
    assert np.abs(shift[in_contact, 0]).max() < 1.0  # shear acts along gravity only
    assert np.abs(shift[outside, 1]).mean() < 0.3 * expected_px
    # the ground truth says the same as the image
    truth = sheared.marker_displacement_px - still.marker_displacement_px
    assert truth[:, 1].max() == pytest.approx(expected_px, rel=0.1)


def test_ground_truth_is_consistent_with_the_contact() -> None:
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    for name in ("hard_rubber_block", "pvc_pipe"):
        obj = get_object(name)
        contact = held_contact(name, 1.0)
        frame = renderer.render(contact, obj, 20)
        assert frame.image.shape == (240, 320, 3) and frame.indentation_mm.dtype == np.float32
        assert frame.contact_mask.shape == frame.indentation_mm.shape == (240, 320)
        px_area = (renderer.gel.pad_length_mm / 320) * (renderer.gel.pad_height_mm / 240)
        patch_px = contact.contact_length_mm * contact.contact_width_mm / px_area
        assert frame.contact_mask.sum() == pytest.approx(patch_px, rel=0.12)
        inside = frame.indentation_mm[frame.contact_mask]
        assert inside.min() > 0
        assert frame.indentation_mm.max() == pytest.approx(contact.gel_indentation_mm, rel=0.2)
        rows = np.nonzero(frame.contact_mask.any(axis=1))[0]
        far = frame.indentation_mm[: max(0, rows.min() - 40)]
        assert far.size == 0 or np.abs(far).max() < 0.05 * contact.gel_indentation_mm
        assert frame.marker_positions_px.shape == frame.marker_displacement_px.shape == (63, 2)
        assert np.allclose(frame.marker_positions_px, renderer.marker_base_px + frame.marker_displacement_px)
        detected = marker_centroids(frame.image)
        for position in frame.marker_positions_px[frame.marker_positions_px[:, 1] > 30]:
            assert np.min(np.linalg.norm(detected - position, axis=1)) < 1.0


@pytest.mark.parametrize("name", ["wood_block", "hard_rubber_block", "pvc_pipe", "pringles_can"])
def test_frames_change_monotonically_with_closure(name: str) -> None:
    renderer = TactileRenderer("SIM2-0002", effects=CLEAN)
    reference = renderer.reference_image()
    obj = get_object(name)
    changes = [change(renderer.render(held_contact(name, c), obj, 20).image, reference)
               for c in (0.4, 0.7, 1.0, 1.4)]
    assert all(b >= a - 0.3 for a, b in zip(changes, changes[1:], strict=False))
    assert changes[-1] > changes[0] + 2


def test_frames_show_approaching_slip() -> None:
    """As the active gripper opens towards its slip opening the gel relaxes and the shear grows."""
    obj = get_object("hard_rubber_block")
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    world = World(obj, SimClock())
    world.attach_opening(1, lambda t: obj.width_mm - 2.0 + 0.9 * t)  # opening 0.9 mm/s
    world.attach_opening(2, lambda _t: obj.width_mm - 2.0)
    states = [world.state(t).agent(1) for t in (0.2, 1.0, 1.8, 2.2)]
    assert [s.slipping for s in states] == [False, False, False, True]
    assert states[0].shear_mm < states[2].shear_mm
    frames = [renderer.render(s, obj, 20) for s in states]
    assert all(change(a.image, b.image) > 1.0 for a, b in zip(frames, frames[1:], strict=False))


def test_bag_texture_slides_with_slip() -> None:
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    bag = get_object("coffee_bean_bag")
    contact = held_contact("coffee_bean_bag", 6.0)
    slid = replace(contact, slip_mm=1.0, patch_centre_mm=contact.patch_centre_mm - 1.0,
                   imprint_axis_mm=contact.imprint_axis_mm - 1.0)
    before = renderer.render(contact, bag, 20).indentation_mm
    after = renderer.render(slid, bag, 20).indentation_mm
    expected_px = 1.0 / (renderer.gel.pad_height_mm / 240)
    errors = {s: float(np.abs(after[60 + s: 200 + s] - before[60:200]).mean()) for s in range(0, 30)}
    best = min(errors, key=errors.get)
    assert best == pytest.approx(expected_px, abs=2)
    assert errors[best] < 0.5 * errors[0]


# -- beside real frames --------------------------------------------------------------------------------------


def test_marker_detector_finds_a_regular_grid_on_real_frames(letac_sample: Path) -> None:
    """The dot finder the shear test relies on works on real GelSight frames too."""
    for path in (next(letac_sample.glob("empty/*/*.jpg")), next(letac_sample.glob("hard_rubber/*/*.jpg"))):
        real = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        centres = marker_centroids(real)
        assert len(centres) > 100
        spacing = nearest_distances(centres)
        assert spacing.std() / np.median(spacing) < 0.3


def test_synthetic_contact_changes_frames_about_as_much_as_real_contact(letac_sample: Path) -> None:
    def load(pattern: str) -> list[np.ndarray]:
        return [cv2.imread(str(p)).astype(np.float64) for p in sorted(letac_sample.glob(pattern))]

    empty = np.mean(load("empty/*/*.jpg"), axis=0)
    real = np.median([change(frame, empty) for frame in load("hard_rubber/*/*.jpg")])
    noise = np.median([change(frame, empty) for frame in load("empty/*/*.jpg")])
    renderer = TactileRenderer("SIM1-0001")
    reference = renderer.reference_image()
    synthetic = change(renderer.render(held_contact("hard_rubber_block", 1.0), get_object("hard_rubber_block"),
                                       20).image, reference)
    synthetic_noise = change(renderer.render(held_contact("hard_rubber_block", -3.0), None, 20).image, reference)
    assert 0.5 * real < synthetic < 3 * real
    assert synthetic_noise < 3 * max(noise, 1.0)


# -- snapshots -----------------------------------------------------------------------------------------------


def test_write_snapshot_is_a_png_of_both_sensors(tmp_path: Path) -> None:
    out = write_snapshot("pvc_pipe", 32.0, tmp_path / "pvc.png")
    assert out == tmp_path / "pvc.png"
    written = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    assert written.shape == (240, 640, 3)
    assert np.array_equal(written, render_snapshot("pvc_pipe", 32.0))
    left, right = written[:, :320], written[:, 320:]
    assert change(left, right) > 5
    open_wide = render_snapshot("pvc_pipe", 40.0)
    assert change(written, open_wide) > 5  # no contact with the fingers clear of the pipe
    assert render_snapshot("empty", 10.0).shape == (240, 640, 3)


def test_snapshot_bad_input_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist") as excinfo:
        write_snapshot("pvc_pipe", 32.0, tmp_path / "missing" / "pvc.png")
    assert "missing" in str(excinfo.value) and "\n" not in str(excinfo.value)
    with pytest.raises(UsageError, match=r"\.png"):
        write_snapshot("pvc_pipe", 32.0, tmp_path / "pvc.jpg")
    with pytest.raises(UsageError, match="valid objects"):
        render_snapshot("anvil", 30.0)
    with pytest.raises(UsageError, match="opening"):
        render_snapshot("pvc_pipe", -1.0)
    folder = tmp_path / "taken.png"
    folder.mkdir()
    with pytest.raises(DataError, match="cannot write .*taken.png"):
        write_snapshot("pvc_pipe", 32.0, folder, overwrite=True)


def test_a_snapshot_replaces_a_file_only_when_asked(tmp_path: Path) -> None:
    out = tmp_path / "pvc.png"
    out.write_bytes(b"the user's own file")
    with pytest.raises(DataError, match="already exists") as excinfo:
        write_snapshot("pvc_pipe", 32.0, out)
    assert "\n" not in str(excinfo.value)
    assert out.read_bytes() == b"the user's own file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pvc.png"]  # no staged leftover
    write_snapshot("pvc_pipe", 32.0, out, overwrite=True)
    assert cv2.imread(str(out)).shape == (240, 640, 3)


def test_the_slip_annulus_lags_the_stick_zone_in_the_markers() -> None:
    """Cattaneo-Mindlin: with the same tangential displacement, markers near the contact's edge move less than
    those at its centre once an annulus slips (stick fraction 0.3), and as much with no annulus (1)."""
    renderer = TactileRenderer("SIM1-0001", effects=CLEAN)
    obj = get_object("hard_rubber_block")
    contact = replace(held_contact("hard_rubber_block", 2.0), shear_mm=0.3)
    centre = renderer.frame_size[1] - contact.patch_centre_mm / (renderer.gel.pad_height_mm / 240)
    half = contact.contact_width_mm / (renderer.gel.pad_height_mm / 240) / 2
    rows = renderer.marker_base_px[:, 1]
    middle, edge = np.abs(rows - centre) < 0.3 * half, np.abs(np.abs(rows - centre) - 0.9 * half) < 0.15 * half
    assert middle.any() and edge.any()

    def lag(stick: float) -> float:
        shift = renderer.render(replace(contact, stick_fraction=stick), obj, 20).marker_displacement_px[:, 1]
        return float(shift[edge].mean() / shift[middle].mean())

    assert lag(0.3) < 0.85 * lag(1.0)


@pytest.mark.parametrize("material", ["wood", "gel", "foam", "hard_rubber", "dowel", "soft_rod"])
def test_every_training_material_shows_an_imprint_where_it_is_held(material: str) -> None:
    """At two gripper counts inside the world's slippage opening (the default target) every training material
    changes thousands of its sensor's pixels by more than the noise (foam by its cells, the rest by their shape
    too), where a frame of nothing pressed changes next to none: its frames do not look like `empty`'s."""
    from gripkit.dataset.labels import NOMINAL_MM_PER_COUNT
    from gripkit.dataset.protocol import load_materials
    from gripkit.sim.grip import slip_opening_mm

    preset = load_materials()[material]
    obj = get_object(preset.sim_object)
    held = slip_opening_mm(obj, 1, preset.initial_width_mm) - 2 * NOMINAL_MM_PER_COUNT
    world = World(obj, SimClock())
    world.attach_opening(1, lambda _t: held)
    world.attach_opening(2, lambda _t: preset.initial_width_mm)
    renderer = TactileRenderer("SIM1-0001")
    reference = renderer.reference_image().astype(np.int16)

    def changed_px(image: np.ndarray) -> int:
        return int((np.abs(image.astype(np.int16) - reference).max(axis=2) > 8).sum())

    assert changed_px(renderer.render(world.state(LIFT_AFTER_S + 1.0).agent(1), obj, 30).image) > 5000, material
    empty = World(None, SimClock())
    assert changed_px(renderer.render(empty.state(0.5).agent(1), None, 31).image) < 500
