"""The 1-D profiles the tactile renderer builds contact shapes from (separable: x along the object, y along
gravity), and the blurs that spread them as the gel does. Pure numpy."""

from __future__ import annotations

import math

import numpy as np


def gaussian_kernel(sigma_px: float) -> np.ndarray:
    radius = max(1, int(math.ceil(3 * sigma_px)))
    x = np.arange(-radius, radius + 1, dtype=np.float32)
    kernel = np.exp(-0.5 * (x / sigma_px) ** 2)
    return (kernel / kernel.sum()).astype(np.float32)


def blur_profile(profile: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Blur a 1-D profile, extending its end values: a contact running off the frame has no edge there."""
    radius = kernel.size // 2
    return np.convolve(np.pad(profile, radius, mode="edge"), kernel, "valid")


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def band(coords: np.ndarray, centre: float, half: float, edge_px: float, extent: int) -> np.ndarray:
    """1 inside [centre − half, centre + half] with rounded ends; ends beyond the frame stay full."""
    low, high = centre - half, centre + half
    rise = np.ones_like(coords) if low <= 0 else smoothstep((coords - low) / max(edge_px, 1e-3))
    fall = np.ones_like(coords) if high >= extent - 1 else smoothstep((high - coords) / max(edge_px, 1e-3))
    return rise * fall


def hertz_profile(coords: np.ndarray, centre: float, half: float, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """(gel surface, object profile) across a line contact, 1 on its axis: a parabola down to `edge` at the patch
    edge, then relaxing outside with the same slope (the object's own profile stops at the edge)."""
    u = np.abs(coords - centre) / max(half, 1e-3)
    inside = 1 - (1 - edge) * u * u
    outside = edge * np.exp(np.minimum(-2 * (1 - edge) * (u - 1) / max(edge, 1e-3), 0.0))
    return np.where(u <= 1, inside, outside), np.where(u <= 1, inside, 0.0)


def dome(coords: np.ndarray, centre: float, half: float) -> np.ndarray:
    """A bulging face pressed flat-ish: sqrt(1 − u²) across the patch."""
    u = (coords - centre) / max(half, 1e-3)
    return np.sqrt(np.clip(1 - u * u, 0, None))
