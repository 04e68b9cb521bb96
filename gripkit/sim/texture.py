"""What a surface's texture presses into the gel: its relief, and how much of it the gel takes at a pressure.

A GelSight elastomer conforms to fine relief (Johnson & Adelson 2009 image micron-deep print and grain), which is
how a Mini shows wood grain, a label's ink, a peel's veins or a foam's cells even where the object's shape
leaves only a faint imprint. Two laws, both for an elastic half-space (Johnson, *Contact Mechanics*, 1985):

- **Relief** (grain, print, peel): a surface of relief r and pitch λ is pressed flat against the gel at
  p* = π E* r / λ (§13.2, a wavy surface in full contact); below that the gel follows the share p/p* of it, and
  of what it follows the gel takes its share of the deformation (a soft object flattens its own relief).
- **Cells** (open-cell foam): the struts touch the gel at small discs of radius a, each carrying the load of one
  cell, p·λ²; a uniformly loaded disc sinks 2P/(π a E*) into a half-space (§3.4), up to the cell's relief.

Patterns are unit height maps (0..1) drawn once per sensor, object and frame size; the renderer scales them by
the depth at each pixel's pressure. Pure numpy and OpenCV.
"""

from __future__ import annotations

import math
import zlib

import cv2
import numpy as np

from gripkit.sim.catalog import ObjectSpec
from gripkit.sim.contact import GEL_POISSON, effective_modulus_mpa, gel_share, plane_modulus_mpa


def texture_depth_mm(obj: ObjectSpec, gel_mpa: float, pressure_mpa: np.ndarray | float) -> np.ndarray | float:
    """Depth of the texture's imprint in the gel at a contact pressure (MPa): 0 for a smooth surface."""
    kind, relief, pitch = obj.texture, obj.texture_relief_mm, obj.texture_pitch_mm
    p = np.maximum(pressure_mpa, 0.0)
    if kind == "smooth" or relief <= 0 or pitch <= 0:
        return p * 0.0
    if kind == "cells":
        radius = obj.texture_contact_radius_mm
        sink = 2.0 * p * pitch * pitch / (math.pi * radius * plane_modulus_mpa(gel_mpa, GEL_POISSON))
        return np.minimum(sink, relief)
    e_star = effective_modulus_mpa(gel_mpa, obj.surface_modulus_mpa)
    full = math.pi * e_star * relief / pitch
    return relief * gel_share(gel_mpa, obj.surface_modulus_mpa) * np.minimum(p / full, 1.0)


def texture_pattern(
    obj: ObjectSpec, size_px: tuple[int, int], mm_per_px: tuple[float, float], serial: str
) -> np.ndarray:
    """The unit relief (H×W float32, 0..1: 1 where the surface presses deepest) of `obj` as this sensor sees
    it; the same object on another sensor (or at another spot) gets another draw of the same statistics."""
    width, height = size_px
    if obj.texture == "smooth":
        return np.zeros((height, width), np.float32)
    rng = np.random.default_rng([zlib.crc32(obj.name.encode()), zlib.crc32(serial.encode())])
    pitch_x, pitch_y = obj.texture_pitch_mm / mm_per_px[0], obj.texture_pitch_mm / mm_per_px[1]
    if obj.texture == "cells":
        pattern = _cells(rng, width, height, pitch_x, pitch_y)
    elif obj.texture == "grain":
        pattern = _streaks(rng, width, height, pitch_y, along_px=20 * pitch_x)
    elif obj.texture == "peel":
        pattern = _streaks(rng, width, height, pitch_y, along_px=60 * pitch_x)
    else:  # print: blotches of ink at the pitch, as a halftone or lettering leaves
        pattern = _blobs(rng, width, height, pitch_x, pitch_y)
    low, high = float(pattern.min()), float(pattern.max())
    return ((pattern - low) / max(high - low, 1e-6)).astype(np.float32)


def _cells(rng: np.random.Generator, width: int, height: int, pitch_x: float, pitch_y: float) -> np.ndarray:
    """Open cells: the struts (cell walls) press in; a Voronoi network of the distance to the nearest centre."""
    count = int(width * height / max(pitch_x * pitch_y, 1.0)) + 1
    canvas = np.full((height, width), 255, np.uint8)
    xs = rng.uniform(0, width, count).astype(int)
    ys = rng.uniform(0, height, count).astype(int)
    canvas[np.clip(ys, 0, height - 1), np.clip(xs, 0, width - 1)] = 0
    distance = cv2.distanceTransform(canvas, cv2.DIST_L2, 3)
    # walls halfway between centres: where the distance peaks; struts are narrow, so keep a thin ridge
    ridge = distance / max(0.5 * math.sqrt(pitch_x * pitch_y), 1.0)
    return np.clip(ridge, 0.0, 1.0) ** 3


def _streaks(rng: np.random.Generator, width: int, height: int, pitch_y: float, along_px: float) -> np.ndarray:
    """Ridges along the object's length (image x), spaced `pitch_y` across it, each wandering and fading."""
    noise = rng.normal(0, 1, (height, width)).astype(np.float32)
    streaks = cv2.GaussianBlur(noise, (0, 0), sigmaX=max(along_px / 3, 1.0), sigmaY=max(pitch_y / 4, 0.5))
    return np.abs(streaks)


def _blobs(rng: np.random.Generator, width: int, height: int, pitch_x: float, pitch_y: float) -> np.ndarray:
    noise = rng.normal(0, 1, (height, width)).astype(np.float32)
    blobs = cv2.GaussianBlur(noise, (0, 0), sigmaX=max(pitch_x / 4, 0.5), sigmaY=max(pitch_y / 4, 0.5))
    return np.clip(blobs, 0.0, None)
