"""The validator's check of one complete sub-trial's labels and targets against the rule of
`gripkit.dataset.labels`, for each format version.

Format 1 is checked as it was written (each gripper's label within 0.05 mm of its own last opening; the
reader relabels it). Format 2 is checked against its rule: both agents' label and every frame's stored
target_mm agree with the slippage opening S (or, for `empty`, with each frame's opening plus the displacement).
Format 3 also checks the phases (light contact first and only in sub-trial 1, then the opening steps, then the
frames past slip, each past S), that S is the widest opening step, and the targets by the recorded rule, margin
and gripper counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gripkit.dataset import labels as rule
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.protocol import EMPTY_MATERIAL
from gripkit.errors import UsageError

LABEL_TOLERANCE_MM = 0.05
"""Format 1: how far a label may lie from the gripper's last measured opening."""
_EXACT_MM = 1e-6
"""Format 2 stores what the rule computes: anything further off was edited."""


@dataclass(frozen=True)
class SubTrialLabels:
    """What a complete sub-trial's labels are checked against."""

    version: int
    material: str
    active_agent: int
    agents: int
    imported: bool
    trial_slip_opening_mm: Any
    """trial.json's slip_opening_mm: an imported trial's label, which its sub-trials' S must equal."""
    sub_trial: int = 1


def folder_slip_opening_mm(meta: dict[str, Any], records: list[FrameRecord], ctx: SubTrialLabels) -> float | None:
    """The opening a complete sub-trial's folder name must carry: S, or (empty, format 2) the active gripper's
    last opening; None where the labels are too broken to say."""
    labels = meta.get("labels_mm")
    if ctx.version >= 2 and ctx.material == EMPTY_MATERIAL:
        return rule.slippage_opening_mm(records[-1].measured_opening_mm[ctx.active_agent - 1]) if records else None
    if isinstance(labels, dict) and _finite(labels.get(str(ctx.active_agent))):
        return float(labels[str(ctx.active_agent)])
    return None


def label_problems(
    meta: dict[str, Any], raw_frames: list[Any], records: list[FrameRecord], ctx: SubTrialLabels
) -> list[str]:
    """Problems of a complete sub-trial's frames.json labels and targets (empty when they follow the rule)."""
    labels = meta.get("labels_mm")
    agents = range(1, ctx.agents + 1)
    shape = "{" + ", ".join(f'"{a}": mm' for a in agents) + "}"
    if ctx.version == 1:
        if not (isinstance(labels, dict) and all(_finite(labels.get(str(a))) for a in agents)):
            return [f"labels_mm must be {shape}, got {labels!r}"]
        return _format_1_gaps(labels, records)
    if ctx.material == EMPTY_MATERIAL:
        found = [] if labels is None else [f"labels_mm must be null in an empty sub-trial (no slippage opening), "
                                            f"got {labels!r}"]
        found += _rule_fields(meta, rule.EMPTY_RULE)
        if meta.get("empty_target_displacement_mm") != rule.EMPTY_TARGET_DISPLACEMENT_MM:
            found.append(
                f"empty_target_displacement_mm is {meta.get('empty_target_displacement_mm')!r}, the rule's is "
                f"{rule.EMPTY_TARGET_DISPLACEMENT_MM}"
            )
        return found + _target_problems(raw_frames, records, ctx, None)
    if not (isinstance(labels, dict) and all(_finite(labels.get(str(a))) for a in agents)):
        return [f"labels_mm must be {shape}, got {labels!r}"]
    slip = float(labels[str(ctx.active_agent)])
    found = [
        f"labels_mm[{a}] is {labels[str(a)]:.2f} mm, expected {slip:.2f} mm: every agent's label is the "
        "sub-trial's slippage opening (the active agent's)"
        for a in agents
        if abs(float(labels[str(a)]) - slip) > _EXACT_MM
    ]
    if ctx.imported:
        if not (_finite(ctx.trial_slip_opening_mm) and abs(ctx.trial_slip_opening_mm - slip) <= _EXACT_MM):
            found.append(
                f"labels_mm {slip:.2f} mm is not the trial's label (trial.json slip_opening_mm "
                f"{ctx.trial_slip_opening_mm!r})"
            )
    elif records and ctx.version >= 3:
        active = [r.measured_opening_mm[ctx.active_agent - 1] for r in records]
        widest = rule.observed_slip_opening_mm(active, [r.opening_phase for r in records])
        if widest is None or abs(widest - slip) > _EXACT_MM:
            found.append(
                f"labels_mm {slip:.2f} mm is not the slippage opening: the active gripper's widest opening step is "
                + ("missing" if widest is None else f"{widest:.2f} mm")
            )
        found += _phase_problems(records, ctx, slip)
    elif records:
        last = records[-1].measured_opening_mm[ctx.active_agent - 1]
        if abs(rule.slippage_opening_mm(last) - slip) > _EXACT_MM:
            found.append(
                f"labels_mm {slip:.2f} mm is not the slippage opening: the active gripper's last measured opening "
                f"is {last:.2f} mm"
            )
    if ctx.version >= 3 and not ctx.imported:
        settings, counts, more = _format_3_rule(meta, ctx.agents)
        return found + more + _target_problems(raw_frames, records, ctx, slip, settings, counts)
    found += _rule_fields(meta, rule.SLIPPAGE_RULE)
    return found + _target_problems(raw_frames, records, ctx, slip)


def interrupted_label_problems(meta: dict[str, Any], version: int) -> list[str]:
    """Format 2: an interrupted sub-trial never reached a slippage opening, so it has no label."""
    if version >= 2 and meta.get("labels_mm") is not None:
        return [f"labels_mm must be null in an interrupted sub-trial, got {meta.get('labels_mm')!r}"]
    return []


def _format_1_gaps(labels: dict[str, Any], records: list[FrameRecord]) -> list[str]:
    if not records:
        return []
    found = []
    last = records[-1]
    for agent, opening in enumerate(last.measured_opening_mm, start=1):
        gap = abs(labels[str(agent)] - opening)
        if gap > LABEL_TOLERANCE_MM:
            found.append(
                f"labels_mm[{agent}] {labels[str(agent)]:.2f} mm is {gap:.2f} mm from the gripper's last measured "
                f"opening {opening:.2f} mm (allowed {LABEL_TOLERANCE_MM} mm)"
            )
    return found


def _rule_fields(meta: dict[str, Any], wanted: str) -> list[str]:
    if meta.get("target_rule") != wanted:
        return [f"target_rule is {meta.get('target_rule')!r}, expected {wanted!r}"]
    return []


def _format_3_rule(
    meta: dict[str, Any], agents: int
) -> tuple[rule.TargetSettings | None, tuple[float | None, ...] | None, list[str]]:
    """The recorded rule, margin and gripper counts of a format-3 sub-trial, with what is wrong with them."""
    found: list[str] = []
    settings = None
    try:
        settings = rule.TargetSettings(rule.TargetRule(meta.get("target_rule")), meta.get("target_margin_counts"))
    except (ValueError, UsageError) as exc:
        found.append(f"target_rule {meta.get('target_rule')!r} with target_margin_counts "
                     f"{meta.get('target_margin_counts')!r} is not a rule ({exc})")
    counts = meta.get("mm_per_count")
    if not (isinstance(counts, list) and len(counts) == agents
            and all(c is None or (_finite(c) and 0 < c < 10) for c in counts)):
        found.append(f"mm_per_count must list each agent's gripper count in mm (or null), got {counts!r}")
        counts = None
    if meta.get("slip_opening_source") not in [s.value for s in rule.SlipSource]:  # a list: any JSON value compares
        found.append(f"slip_opening_source must be one of {', '.join(s.value for s in rule.SlipSource)}, got "
                     f"{meta.get('slip_opening_source')!r}")
    return settings, None if counts is None else tuple(counts), found


def _phase_problems(records: list[FrameRecord], ctx: SubTrialLabels, slip: float) -> list[str]:
    """Format 3: the phases in the routine's order, light contact only in sub-trial 1, past-slip frames past S."""
    order = {rule.FramePhase.GRASP: 0, rule.FramePhase.OPEN: 1, rule.FramePhase.PAST_SLIP: 2}
    phases = [r.opening_phase for r in records]
    if any(p not in order for p in phases):
        wrong = next(r for r in records if r.opening_phase not in order)
        return [f"frame {wrong.index}: phase {wrong.opening_phase.value!r} in a slip sub-trial"]
    ranks = [order[p] for p in phases]
    if ranks != sorted(ranks):
        return ["phases are out of the routine's order (grasp, open, past_slip)"]
    found = []
    if ctx.sub_trial != 1 and rule.FramePhase.GRASP in phases:
        found.append(f"light-contact (grasp) frames in sub-trial {ctx.sub_trial}: the grasp is in sub-trial 1")
    for r in records:
        opening = r.measured_opening_mm[ctx.active_agent - 1]
        if r.opening_phase is rule.FramePhase.PAST_SLIP and opening <= slip + _EXACT_MM:
            found.append(f"frame {r.index}: past slip at {opening:.2f} mm, not past the slippage opening {slip:.2f} mm")
            break
    return found


def _target_problems(
    raw_frames: list[Any], records: list[FrameRecord], ctx: SubTrialLabels, slip_opening_mm: float | None,
    settings: rule.TargetSettings | None = rule.PAPER_TARGETS, mm_per_count: tuple[float | None, ...] | None = None,
) -> list[str]:
    """Every frame's stored target_mm against the rule; one line for the first wrong frame and how many are."""
    if not records or len(records) != len(raw_frames) or settings is None:
        return []  # malformed frames (or rule fields) are reported on their own
    expected = rule.frame_targets_mm(ctx.material, [r.measured_opening_mm for r in records], slip_opening_mm,
                                     settings=settings, mm_per_count=mm_per_count)
    wrong: list[tuple[int, Any, list[float]]] = []
    for record, raw, want in zip(records, raw_frames, expected, strict=True):
        stored = raw.get("target_mm") if isinstance(raw, dict) else None
        if not _matches(stored, want):
            wrong.append((record.index, stored, [round(float(v), 4) for v in want]))
    if not wrong:
        return []
    index, stored, want = wrong[0]
    more = f"; {len(wrong)} frames differ" if len(wrong) > 1 else ""
    what = "missing" if stored is None else f"{stored!r}"
    return [f"frame {index}: target_mm is {what}, the rule gives {want}{more}"]


def _matches(stored: Any, wanted: np.ndarray) -> bool:
    if not isinstance(stored, list) or len(stored) != len(wanted) or not all(_finite(v) for v in stored):
        return False
    return bool(np.all(np.abs(np.asarray(stored, dtype=np.float64) - wanted) <= _EXACT_MM))


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
