"""One run's variation of the simulated rig: what its seed draws, so runs differ as real trials do.

A real trial differs from the last in the object itself (no two bananas weigh, grip or give the same), in where
the hand put it between the fingers, in how wide the grippers started, and in the sensors (two Minis never
look alike). `draw_variation` draws each of those from a seed: the object's numbers within the ranges its
catalog entry states (`[objects.NAME.ranges]`; log-uniform for moduli and stiffnesses, which span decades,
uniform otherwise), the rest within the ranges below. The same seed draws the same run; parts left out are
nominal, so `parts=frozenset()` (`--vary none`) is the fixed run of the catalog's values.
"""

from __future__ import annotations

import math
import random
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

from gripkit.control.opening import start_near_mm
from gripkit.drivers.base import GripperLimits
from gripkit.errors import UsageError
from gripkit.sim.catalog import VARIED_KEYS, GelSpec, ObjectSpec


class VaryPart(Enum):
    """What a run may vary."""

    OBJECT = "object"
    """The object's mass, friction, stiffness, size and surface modulus, within its catalog ranges."""
    GRASP = "grasp"
    """Where along the object the grasp falls, and how far the block's face sits off parallel to the pad."""
    START = "start"
    """How much wider than the object the grippers start."""
    SENSORS = "sensors"
    """Each sensor's appearance (gains, lights, markers, noise), as two real Minis differ."""


ALL_PARTS = frozenset(VaryPart)
LOG_UNIFORM_KEYS = frozenset({"stiffness_n_per_mm", "surface_modulus_mpa"})
GRASP_OFFSET_MM = (-10.0, 10.0)
"""ASSUMED: where a hand puts the object along its length, against the grasp's nominal midpoint."""
START_CLEARANCE_MM = 5.0
"""The grippers start this much wider than the object (as `gripkit run-controller --sim --object` does)."""
START_CLEARANCE_RANGE_MM = (3.0, 8.0)
"""ASSUMED: how much wider than the object an operator opens the grippers before a trial."""
FACE_TILT_RANGE_DEG = (0.0, 1.0)
"""ASSUMED: a block's face off parallel to the pad (the catalog's [gel] face_tilt_deg is the nominal)."""


@dataclass(frozen=True)
class RunVariation:
    """The simulated rig of one run, as its seed drew it."""

    seed: int
    parts: frozenset[VaryPart]
    obj: ObjectSpec
    """The object as this run grasps it (its centre of mass moved by the grasp offset)."""
    gel: GelSpec
    grasp_offset_mm: float
    start_clearance_mm: float
    sensor_seeds: tuple[int | None, int | None]
    """Appearance seed of agent 1's and agent 2's sensor; None: the sensor's own look (fixed by its serial)."""

    def start_width_mm(self, limits: Sequence[GripperLimits]) -> float:
        """The opening both grippers start from: the object's width plus this run's clearance
        (`gripkit.control.opening.start_near_mm`)."""
        return start_near_mm(self.obj.width_mm, self.start_clearance_mm, limits)

    def to_json(self) -> dict[str, Any]:
        obj = self.obj
        return {
            "seed": self.seed,
            "parts": sorted(p.value for p in self.parts),
            "object": {key: getattr(obj, key) for key in (*VARIED_KEYS, "com_offset_mm", "height_mm")},
            "face_tilt_deg": self.gel.face_tilt_deg,
            "grasp_offset_mm": self.grasp_offset_mm,
            "start_clearance_mm": self.start_clearance_mm,
            "sensor_seeds": list(self.sensor_seeds),
        }


def parse_vary(text: str) -> frozenset[VaryPart]:
    """`all`, `none`, or a comma-separated list of parts (object, grasp, start, sensors)."""
    words = [w.strip() for w in text.split(",") if w.strip()]
    if words == ["all"]:
        return ALL_PARTS
    if words == ["none"]:
        return frozenset()
    known = {p.value: p for p in VaryPart}
    unknown = [w for w in words if w not in known]
    if not words or unknown:
        what = repr(unknown[0]) if unknown else "nothing"
        raise UsageError(f"the varied parts {what} are not all, none or a list of {', '.join(known)}",
                         settings=("the varied parts",))
    return frozenset(known[w] for w in words)


def draw_variation(obj: ObjectSpec, gel: GelSpec, seed: int, parts: frozenset[VaryPart] = ALL_PARTS) -> RunVariation:
    """The run of `obj` that `seed` draws, varying `parts` (the others nominal)."""
    rng = random.Random(zlib.crc32(f"{obj.name}:{seed}".encode()))
    varied = _drawn_object(obj, rng) if VaryPart.OBJECT in parts and not obj.is_empty else obj
    offset, tilt = 0.0, gel.face_tilt_deg
    if VaryPart.GRASP in parts and not obj.is_empty:
        offset = rng.uniform(*GRASP_OFFSET_MM)
        tilt = rng.uniform(*FACE_TILT_RANGE_DEG)
        varied = replace(varied, com_offset_mm=varied.com_offset_mm - offset)
    clearance = rng.uniform(*START_CLEARANCE_RANGE_MM) if VaryPart.START in parts else START_CLEARANCE_MM
    sensors: tuple[int | None, int | None] = (None, None)
    if VaryPart.SENSORS in parts:
        sensors = (rng.randrange(2**31), rng.randrange(2**31))
    return RunVariation(
        seed=seed, parts=parts, obj=varied, gel=replace(gel, face_tilt_deg=tilt), grasp_offset_mm=offset,
        start_clearance_mm=clearance, sensor_seeds=sensors,
    )


def _drawn_object(obj: ObjectSpec, rng: random.Random) -> ObjectSpec:
    values: dict[str, float] = {}
    for key, low, high in obj.ranges:
        if key in LOG_UNIFORM_KEYS:
            values[key] = math.exp(rng.uniform(math.log(low), math.log(high)))
        else:
            values[key] = rng.uniform(low, high)
    if "width_mm" in values:  # a thicker cylinder is rounder by as much; its height is its width
        scale = values["width_mm"] / obj.width_mm
        if obj.shape == "cylinder":
            values["height_mm"] = obj.height_mm * scale
            if obj.curvature_radius_mm is not None:
                values["curvature_radius_mm"] = obj.curvature_radius_mm * scale
    return replace(obj, **values)
