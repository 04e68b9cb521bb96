"""What both simulated sensors show when both grippers hold an object at one opening (`gripkit sim snapshot`)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from gripkit.clock import SimClock
from gripkit.drivers.agents import AGENTS
from gripkit.errors import DataError, UsageError
from gripkit.files.atomic import write_bytes
from gripkit.sim.catalog import get_object
from gripkit.sim.rig import SIM_SENSOR_SERIALS, sim_limits
from gripkit.sim.settings import SENSOR_SEED
from gripkit.sim.tactile import TactileRenderer
from gripkit.sim.world import World

SETTLE_S = 1.0
"""Simulated time the world runs with both openings fixed before the frames are taken (slips play out)."""
SETTLED_FRAME_INDEX = 1000
"""Frames are taken long after start: past the dark warm-up."""


def render_snapshot(object_name: str, opening_mm: float, *, seed: int = SENSOR_SEED.default) -> np.ndarray:
    """Agent 1's and agent 2's frames side by side (H×2W×3 uint8 RGB) after the world settles with both
    grippers at `opening_mm` around the named catalog object."""
    obj = get_object(object_name)
    stroke_mm = sim_limits().max_opening_mm
    if not (isinstance(opening_mm, int | float) and math.isfinite(opening_mm) and 0 <= opening_mm <= stroke_mm):
        raise UsageError(
            f"snapshot opening must be 0..{stroke_mm:g} mm (the simulated 2F-85's stroke), got {opening_mm!r}"
        )
    world = World(obj, SimClock(), seed=seed)
    for agent in AGENTS:
        world.attach_opening(agent, lambda _t: float(opening_mm))
    state = world.state(SETTLE_S)
    frames = [
        TactileRenderer(serial, seed=seed).render(state.agent(agent), world.object, SETTLED_FRAME_INDEX).image
        for agent, serial in zip(AGENTS, SIM_SENSOR_SERIALS, strict=True)  # the frames a --sim run records
    ]
    return np.hstack(frames)


def write_snapshot(
    object_name: str, opening_mm: float, out: Path, *, seed: int = SENSOR_SEED.default, overwrite: bool = False
) -> Path:
    """Write `render_snapshot` as a PNG at `out` (atomically: a stopped write leaves no half PNG; an existing
    file is replaced only with `overwrite`) and return the path."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise UsageError(f"snapshot file must end in .png, got {out}")
    if not out.parent.is_dir():
        raise DataError(f"cannot write snapshot {out}: folder {out.parent} does not exist")
    image = render_snapshot(object_name, opening_mm, seed=seed)
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise DataError(f"cannot encode snapshot {out} as PNG")
    return write_bytes(out, encoded.tobytes(), overwrite=overwrite)
