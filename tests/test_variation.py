"""A run's variation: drawn from its seed within the catalog's ranges, nominal where not asked, used by the rig."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gripkit.control.opening import start_near_mm
from gripkit.drivers.base import GripperLimits
from gripkit.errors import UsageError
from gripkit.sim.catalog import VARIED_KEYS, default_gel, get_object
from gripkit.sim.rig import build_sim_rig
from gripkit.sim.variation import (
    ALL_PARTS,
    FACE_TILT_RANGE_DEG,
    GRASP_OFFSET_MM,
    START_CLEARANCE_MM,
    START_CLEARANCE_RANGE_MM,
    VaryPart,
    draw_variation,
    parse_vary,
)

OBJECTS = ("banana", "pepperoni_stick", "pringles_can", "pvc_pipe", "coffee_bean_bag", "wood_block", "foam_block")


@pytest.mark.parametrize("name", OBJECTS)
def test_draws_stay_inside_the_stated_ranges_and_differ_between_seeds(name: str) -> None:
    obj, gel = get_object(name), default_gel()
    assert obj.ranges, "every packaged object states its ranges"
    draws = [draw_variation(obj, gel, seed) for seed in range(40)]
    for key, low, high in obj.ranges:
        values = [getattr(d.obj, key) for d in draws]
        assert all(low <= v <= high for v in values), key
        assert max(values) - min(values) > 0.3 * (high - low), f"{key} barely varies over 40 seeds"
    for key in set(VARIED_KEYS) - {k for k, _, _ in obj.ranges}:
        assert all(getattr(d.obj, key) == getattr(obj, key) for d in draws), f"{key} has no range: it stays"
    offsets = [d.grasp_offset_mm for d in draws]
    assert all(GRASP_OFFSET_MM[0] <= o <= GRASP_OFFSET_MM[1] for o in offsets) and len(set(offsets)) == 40
    assert all(d.obj.com_offset_mm == pytest.approx(obj.com_offset_mm - d.grasp_offset_mm) for d in draws)
    assert all(FACE_TILT_RANGE_DEG[0] <= d.gel.face_tilt_deg <= FACE_TILT_RANGE_DEG[1] for d in draws)
    assert all(START_CLEARANCE_RANGE_MM[0] <= d.start_clearance_mm <= START_CLEARANCE_RANGE_MM[1] for d in draws)
    assert len({d.sensor_seeds for d in draws}) == 40
    assert draw_variation(obj, gel, 7) == draws[7], "a seed draws the same run every time"


def test_a_thicker_cylinder_is_rounder_by_as_much() -> None:
    banana = get_object("banana")
    for seed in range(10):
        drawn = draw_variation(banana, default_gel(), seed).obj
        scale = drawn.width_mm / banana.width_mm
        assert drawn.curvature_radius_mm == pytest.approx(banana.curvature_radius_mm * scale)
        assert drawn.height_mm == pytest.approx(banana.height_mm * scale)


def test_vary_none_is_the_catalog_run_and_parts_vary_alone() -> None:
    obj, gel = get_object("pvc_pipe"), default_gel()
    fixed = draw_variation(obj, gel, 3, frozenset())
    assert fixed.obj == obj and fixed.gel == gel and fixed.grasp_offset_mm == 0.0
    assert fixed.start_clearance_mm == START_CLEARANCE_MM and fixed.sensor_seeds == (None, None)
    assert replace(draw_variation(obj, gel, 99, frozenset()), seed=3) == fixed, "the seed changes nothing"
    only_start = draw_variation(obj, gel, 3, frozenset({VaryPart.START}))
    assert only_start.obj == obj and only_start.start_clearance_mm != START_CLEARANCE_MM
    full, short = GripperLimits(2.0, 85.0, 150.0, 100.0), GripperLimits(3.0, 35.0, 150.0, 100.0)
    expected = obj.width_mm + only_start.start_clearance_mm
    assert only_start.start_width_mm([full, full]) == pytest.approx(expected)
    assert only_start.start_width_mm([full, short]) == 35.0, "within every gripper's stroke"
    assert start_near_mm(1.0, 0.5, [full, short]) == 3.0, "no closer than the highest safe minimum"


def test_parse_vary() -> None:
    assert parse_vary("all") == ALL_PARTS and parse_vary("none") == frozenset()
    assert parse_vary("object, sensors") == {VaryPart.OBJECT, VaryPart.SENSORS}
    for bad in ("", "everything", "object,colour"):
        with pytest.raises(UsageError, match="the varied parts .* are not all, none or a list of ") as caught:
            parse_vary(bad)
        assert caught.value.settings == ("the varied parts",)  # the CLI adds --vary


def test_the_rig_builds_the_drawn_run() -> None:
    obj = get_object("banana")
    drawn = draw_variation(obj, default_gel(), 5)
    rig = build_sim_rig("banana", seed=5, variation=drawn)
    fixed = build_sim_rig("banana", seed=5)
    try:
        world = rig.simulation.world
        assert world.object == drawn.obj and world.object.mass_kg != obj.mass_kg
        assert world.gel.face_tilt_deg == drawn.gel.face_tilt_deg
        looks = [s.renderer.reference_image() for s in rig.sensors]
        nominal = [s.renderer.reference_image() for s in fixed.sensors]
        assert all(np.abs(a.astype(float) - b).mean() > 1.0 for a, b in zip(looks, nominal, strict=True))
        assert fixed.simulation.world.object == obj
    finally:
        rig.close()
        fixed.close()
    with pytest.raises(UsageError, match="variation is of banana"):
        build_sim_rig("pvc_pipe", variation=drawn)
