"""The velocity a learned controller is fed: the rate of change of the commanded opening.

The closed loop feeds each tick (command − previous command) / period, as the public deployments do; training and
replay feed the same quantity from a recording, with the sensors' capture times as the clock. One definition,
`fed_velocity_mm_s`, so that the network never sees one kind of velocity in training and another on the rig.
"""

from __future__ import annotations

import numpy as np


def fed_velocity_mm_s(previous_mm: np.ndarray, command_mm: np.ndarray, elapsed_s: np.ndarray | float) -> np.ndarray:
    """(command − previous) / elapsed in mm/s, per element; 0 wherever a command or the time is unknown (NaN) or
    time does not advance (frames of an imported set taken at rest)."""
    step = np.asarray(command_mm, dtype=np.float64) - np.asarray(previous_mm, dtype=np.float64)
    elapsed = np.broadcast_to(np.asarray(elapsed_s, dtype=np.float64), step.shape)
    velocity = np.zeros_like(step)
    valid = np.isfinite(step) & np.isfinite(elapsed) & (elapsed > 0)
    velocity[valid] = step[valid] / elapsed[valid]
    return velocity


def command_velocity_mm_s(commanded_mm: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Per frame and agent of a recording, `fed_velocity_mm_s` from the frame before (0 for the first frame).

    `commanded_mm` and `times_s` have shape (frames, agents)."""
    commanded = np.asarray(commanded_mm, dtype=np.float64)
    times = np.asarray(times_s, dtype=np.float64)
    velocity = np.zeros_like(commanded)
    if commanded.shape[0] >= 2:
        velocity[1:] = fed_velocity_mm_s(commanded[:-1], commanded[1:], np.diff(times, axis=0))
    return velocity
