"""The labels of a dataset: the slippage opening S, which frames are past it, and the terminal target each frame is
trained toward.

This module is the one home of the target rule; the writer, the reader (for every format version), the
validator, the packer, training, replay and the LeTac-MPC importer all call it.

S is observed: the widest measured opening of the active gripper at which the object still held (on the
simulated rig the world says when the grip starts to slide; on a real rig it is the routine's measured width at
the end of its opening steps, as the paper's hand-measured opening). The paper gives every frame of a sub-trial,
for BOTH agents, the terminal target S (Sec. III-B; `TargetRule.PAPER`). A learned plan settles at its target, and
S is the last opening that still holds: a controller that reaches it drops the object by construction (on a rigid
block first touch to gross slip spans about 0.1 mm, under one 2F-85 count). So the default target lies a margin
inside the holding region: S minus `margin_counts` of the gripper's position counts (`TargetRule.MARGIN`), the
same for every frame of the sub-trial whatever the frame's own opening, so frames past S are taught to close.

`empty` (nothing between the fingers) has no slippage opening, and the MPC layer outputs p0 + g(f, v): its
coefficient on the current opening p0 is exactly 1, so identical no-contact images seen at openings from 40 to
28 mm cannot share one absolute target. Its target is a displacement instead: each frame's own opening plus
`EMPTY_TARGET_DISPLACEMENT_MM` ("no contact: keep closing"; LeTac-MPC trains empty frames at 30 mm toward 28.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from gripkit.dataset.protocol import EMPTY_MATERIAL
from gripkit.dataset.target_rule import DEFAULT_MARGIN_COUNTS, MAX_MARGIN_COUNTS, TargetRule
from gripkit.errors import UsageError

SLIP_TOLERANCE_MM = 0.05
"""Formats 1 and 2: an active gripper counts as at its slippage opening from this much below it."""
EMPTY_TARGET_DISPLACEMENT_MM = -1.5
"""The target of an `empty` frame, relative to that frame's own measured opening."""
SLIPPAGE_RULE = "slippage_opening"
EMPTY_RULE = "empty_displacement"
TARGET_RULES = (SLIPPAGE_RULE, EMPTY_RULE)
"""The `target_rule` of formats 1 and 2 (format 3 records a `TargetRule` and its margin)."""
NOMINAL_MM_PER_COUNT = 85.0 / (230 - 3)
"""A 2F-85's count over its nominal band: formats 1 and 2 did not record the grippers' own."""


class FramePhase(StrEnum):
    """What the routine was doing when a frame was recorded (format 3; older formats hold only OPEN frames)."""

    GRASP = "grasp"
    """Light contact while both grippers close onto the object, before the firm grasp (sub-trial 1)."""
    OPEN = "open"
    """The active gripper opening step by step toward the slippage opening: the paper's frames."""
    PAST_SLIP = "past_slip"
    """One to a few counts past the slippage opening: the active grip slides."""
    CLOSE = "close"
    """`empty`: both grippers closing on nothing."""


class SlipSource(StrEnum):
    """How the sub-trial's slippage opening S was observed."""

    WORLD = "world"
    """The simulated world: the widest measured opening at which the active grip still held."""
    ROUTINE = "routine"
    """The routine's measured width at the end of its opening steps (the jittered hand-measured opening)."""


@dataclass(frozen=True)
class TargetSettings:
    """The rule a dataset's targets are computed with; training may ask for another than was recorded."""

    rule: TargetRule = TargetRule.MARGIN
    margin_counts: float = DEFAULT_MARGIN_COUNTS

    def __post_init__(self) -> None:
        if not isinstance(self.rule, TargetRule):
            raise UsageError(f"target rule {self.rule!r} is not one of {', '.join(r.value for r in TargetRule)}")
        margin = self.margin_counts
        if isinstance(margin, bool) or not (isinstance(margin, int | float) and math.isfinite(margin)
                                            and 0 <= margin <= MAX_MARGIN_COUNTS):
            raise UsageError(f"target margin must be 0 to {MAX_MARGIN_COUNTS:g} gripper counts, got {margin!r}")

    @classmethod
    def parse(cls, rule: str, margin_counts: float) -> TargetSettings:
        """From the command line's words; an unknown rule is a `UsageError` naming the known ones."""
        try:
            kind = TargetRule(rule)
        except ValueError:
            raise UsageError(f"target rule {rule!r} is not one of {', '.join(r.value for r in TargetRule)}") from None
        return cls(kind, margin_counts)

    def margin_mm(self, mm_per_count: float | None) -> float:
        """The margin in mm for a gripper of this count; 0 under the paper's rule or without counts (an import)."""
        if self.rule is TargetRule.PAPER or mm_per_count is None:
            return 0.0
        return self.margin_counts * float(mm_per_count)

    def to_json(self) -> dict[str, Any]:
        return {"target_rule": self.rule.value, "target_margin_counts": float(self.margin_counts)}


PAPER_TARGETS = TargetSettings(TargetRule.PAPER, 0.0)


def expected_slip(material: str, agent: int, active_agent: int, opening_mm: float, slip_opening_mm: float) -> bool:
    """Formats 1 and 2: only the active gripper slips, from the slippage opening on; nothing slips in `empty`."""
    return (
        material != EMPTY_MATERIAL and agent == active_agent and opening_mm >= slip_opening_mm - SLIP_TOLERANCE_MM
    )


def frame_slips(agent: int, active_agent: int, phase: FramePhase) -> bool:
    """Format 3: a frame's slip flag: the active gripper, past the slippage opening."""
    return agent == active_agent and phase is FramePhase.PAST_SLIP


def target_rule(material: str) -> str:
    """The format-2 rule name of a material's sub-trials."""
    return EMPTY_RULE if material == EMPTY_MATERIAL else SLIPPAGE_RULE


def rule_fields(material: str, settings: TargetSettings | None = None,
                mm_per_count: Sequence[float | None] | None = None) -> dict[str, Any]:
    """What frames.json records about the rule, so that the data says what its targets are (format 3 with
    `settings`: the rule, its margin and each agent's count)."""
    if material == EMPTY_MATERIAL:
        return {"target_rule": EMPTY_RULE, "empty_target_displacement_mm": EMPTY_TARGET_DISPLACEMENT_MM}
    if settings is None:
        return {"target_rule": SLIPPAGE_RULE}
    counts = None if mm_per_count is None else [None if c is None else float(c) for c in mm_per_count]
    return {**settings.to_json(), "mm_per_count": counts}


def slippage_opening_mm(active_opening_mm: float) -> float:
    """S from the active gripper's measured opening, to 0.01 mm: the value the complete sub-trial's folder name
    carries, so name, labels and targets can never disagree."""
    return round(float(active_opening_mm), 2)


def observed_slip_opening_mm(active_openings_mm: Sequence[float], phases: Sequence[FramePhase]) -> float | None:
    """Format 3: S as the frames show it, the widest measured opening of the active gripper over the OPEN frames
    (every one of them still held); None without an OPEN frame."""
    held = [float(o) for o, p in zip(active_openings_mm, phases, strict=True) if p is FramePhase.OPEN]
    return slippage_opening_mm(max(held)) if held else None


def sub_trial_labels_mm(material: str, slip_opening_mm: float | None, agents: int) -> dict[str, float] | None:
    """frames.json's labels_mm: S for every agent, or None where there is no slippage opening (empty)."""
    if material == EMPTY_MATERIAL or slip_opening_mm is None:
        return None
    return {str(agent): float(slip_opening_mm) for agent in range(1, agents + 1)}


def frame_targets_mm(
    material: str,
    measured_opening_mm: Any,
    slip_opening_mm: float | None,
    *,
    settings: TargetSettings = PAPER_TARGETS,
    mm_per_count: Sequence[float | None] | None = None,
) -> np.ndarray:
    """(frames, agents) terminal targets: S minus each agent's margin everywhere, or (empty) each frame's opening
    plus the displacement. Without `settings` the paper's rule (S itself)."""
    openings = np.asarray(measured_opening_mm, dtype=np.float64)
    if openings.ndim != 2:
        raise ValueError(f"measured openings must be (frames, agents), got shape {openings.shape}")
    if material == EMPTY_MATERIAL:
        return openings + EMPTY_TARGET_DISPLACEMENT_MM
    if slip_opening_mm is None or not math.isfinite(slip_opening_mm):
        raise ValueError("a slippage-opening target needs a finite slippage opening")
    agents = openings.shape[1]
    counts = list(mm_per_count) if mm_per_count is not None else [None] * agents
    if len(counts) != agents:
        raise ValueError(f"mm_per_count must give one value per agent ({agents}), got {len(counts)}")
    margins = np.array([settings.margin_mm(c) for c in counts], dtype=np.float64)
    return np.broadcast_to(float(slip_opening_mm) - margins, openings.shape).copy()


def stored_slip_opening_mm(labels_mm: Any, active_agent: Any) -> float | None:
    """S as frames.json of any format stores it: the active agent's label (format 1 gave the stationary agent
    its own held opening, which the rule replaces by this one). None where labels_mm is null."""
    if labels_mm is None:
        return None
    if not isinstance(labels_mm, dict) or str(active_agent) not in labels_mm:
        raise ValueError(f"labels_mm must map agent {active_agent} to its slippage opening, got {labels_mm!r}")
    value = float(labels_mm[str(active_agent)])
    if not math.isfinite(value):
        raise ValueError(f"labels_mm[{active_agent}] must be a finite opening, got {value}")
    return value


def sub_trial_targets_mm(
    material: str,
    complete: bool,
    measured_opening_mm: Any,
    slip_opening_mm: float | None,
    *,
    settings: TargetSettings = PAPER_TARGETS,
    mm_per_count: Sequence[float | None] | None = None,
) -> np.ndarray | None:
    """The targets of a sub-trial as read back, or None for an interrupted one (its last opening is no
    slippage opening) and for a slip sub-trial without a stored slippage opening."""
    openings = np.asarray(measured_opening_mm, dtype=np.float64)
    if not complete or openings.size == 0:
        return None
    if material != EMPTY_MATERIAL and slip_opening_mm is None:
        return None
    return frame_targets_mm(material, openings, slip_opening_mm, settings=settings, mm_per_count=mm_per_count)
