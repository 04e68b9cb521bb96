"""The frames of a recorded trial on one time axis, their targets by the rule, and the JSON numbers replay writes.

Shared by the summary, the controller run over a trial, the rig replay and the trial plot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gripkit.dataset import FrameRecord, SubTrial, Trial

AGENTS = (1, 2)
"""The rig's agents; a one-sensor dataset (an import) has agent 1 only."""


@dataclass(frozen=True)
class TrialFrame:
    """One recorded pair, located in its sub-trial."""

    sub: SubTrial
    record: FrameRecord


def trial_frames(trial: Trial) -> list[TrialFrame]:
    """All recorded pairs of the trial in order: sub-trial by sub-trial, frame by frame."""
    return [TrialFrame(sub, record) for sub in trial.sub_trials() for record in sub.frames]


def frame_targets_mm(sub: SubTrial) -> np.ndarray:
    """(F, agents) each frame's target by the rule; NaN where the sub-trial has none (interrupted)."""
    targets = sub.targets_mm
    return np.full((len(sub.frames), sub.agents), math.nan) if targets is None else targets


def finite(values: Any) -> np.ndarray:
    """The finite entries of `values` as a float array."""
    array = np.asarray(values, dtype=float)
    return array[np.isfinite(array)]


def finite_mean(values: np.ndarray) -> float | None:
    """The mean of the finite entries; None where there is none."""
    kept = values[np.isfinite(values)]
    return float(kept.mean()) if kept.size else None


def json_number(value: Any) -> float | None:
    """A number for JSON: None for NaN and inf (the files are written with allow_nan=False)."""
    value = float(value)
    return value if math.isfinite(value) else None
