"""Every frame of a recorded trial through a weights bundle's controller, as training sees it.

The images go in the bundle's agent order, p = measured openings, v = the velocities of the commanded openings
(`gripkit.control.feedback`, as in training); the controller's predicted target per agent is its last planned
opening p_N, set against each frame's target by the rule of
`gripkit.dataset.labels` (whatever the format version). The step is the closed loop's own
(`LearnedMPCController` through `ControllerStep`), run unbounded and unclamped: the plan is the unconstrained
layer, the one training fits. An encoder fed the frame minus the no-contact reference gets the trial's
own references. A single-agent bundle runs on each gripper alone.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.control.bundle.weights import load_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.factory import make_controller
from gripkit.control.feedback import command_velocity_mm_s
from gripkit.control.loop.step import ControllerStep
from gripkit.dataset import FRAMES_FILE, Trial
from gripkit.errors import DataError, UsageError
from gripkit.replay.frames import AGENTS, TrialFrame, finite_mean, frame_targets_mm, json_number, trial_frames


@dataclass(frozen=True)
class TrialPredictions:
    """The controller over every frame; arrays are per frame and in the dataset's agent order (1, 2)."""

    trial: str
    weights: str
    kind: str
    agent_order: tuple[int, ...]
    """The dataset agents fed to the bundle's agent slots, in the bundle's order (single-agent: each alone)."""
    sub_trial: np.ndarray
    """(F,) sub-trial index of each frame."""
    frame: np.ndarray
    """(F,) frame index inside its sub-trial."""
    opening_mm: np.ndarray
    """(F, A) measured openings, the p fed to the MPC (A agents: 2, or 1 for a one-sensor import)."""
    velocity_mm_s: np.ndarray
    """(F, A) the commanded openings' velocities, the v fed to the MPC (as in training)."""
    label_mm: np.ndarray
    """(F, A) each frame's target by the rule of `gripkit.dataset.labels` (NaN where a sub-trial has none)."""
    plan_mm: np.ndarray
    """(F, A, N) the planned openings p_1..p_N."""
    notes: tuple[str, ...] = ()

    @property
    def target_mm(self) -> np.ndarray:
        """(F, A) the controller's predicted target: its last planned opening p_N."""
        return self.plan_mm[:, :, -1]

    @property
    def error_mm(self) -> np.ndarray:
        """(F, A) predicted target minus label."""
        return self.target_mm - self.label_mm

    def per_sub_trial(self) -> list[dict[str, Any]]:
        """Mean absolute error and the last frame's target per agent, per sub-trial."""
        rows = []
        for index in dict.fromkeys(self.sub_trial.tolist()):
            mask = self.sub_trial == index
            errors = np.abs(self.error_mm[mask])
            rows.append(
                {
                    "sub_trial": int(index),
                    "mean_abs_error_mm": [finite_mean(errors[:, i]) for i in range(errors.shape[1])],
                    "last_target_mm": [json_number(v) for v in self.target_mm[mask][-1]],
                }
            )
        return rows

    def to_json(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "weights": self.weights,
            "kind": self.kind,
            "agent_order": list(self.agent_order),
            "notes": list(self.notes),
            "per_sub_trial": self.per_sub_trial(),
            "frames": [
                {
                    "sub_trial": int(self.sub_trial[k]),
                    "frame": int(self.frame[k]),
                    "opening_mm": [json_number(v) for v in self.opening_mm[k]],
                    "label_mm": [json_number(v) for v in self.label_mm[k]],
                    "target_mm": [json_number(v) for v in self.target_mm[k]],
                    "error_mm": [json_number(v) for v in self.error_mm[k]],
                }
                for k in range(len(self.sub_trial))
            ],
        }


def predict_over_trial(trial: Trial, weights_path: Path) -> TrialPredictions:
    """Encode and plan every frame of `trial` with the bundle at `weights_path` (checked on load)."""
    bundle = load_weights(weights_path)
    frames = trial_frames(trial)
    if not frames:
        raise UsageError(f"{trial.path}: no recorded frames to run the controller over")
    agents = trial.dataset.agents
    kind = ControllerKind(bundle.kind)
    if agents == 1 and kind is ControllerKind.TWO_AGENT:
        raise UsageError(
            f"{weights_path} is a two-agent controller and {trial.dataset.root} records one sensor: "
            "run single-agent weights over it"
        )
    if agents == 1:
        order, notes = [1], []
    else:
        order, notes = bundle_agent_order(bundle.kind, bundle.model_card, trial.dataset.meta.get("rig"))
    # the dataset agent in each of the controller's gripper slots: the bundle's order, or each gripper alone
    slots = [a - 1 for a in order] if kind is ControllerKind.TWO_AGENT else list(range(agents))
    openings = np.array([f.record.measured_opening_mm for f in frames], dtype=float)
    for item, row in zip(frames, openings, strict=True):
        if not np.isfinite(row).all():
            raise DataError(f"{item.sub.path / FRAMES_FILE}: frame {item.record.index} has no measured opening")
    velocities = _fed_velocities(frames)
    labels = _targets_of(frames, agents)
    controller = make_controller(kind, weights=bundle, grippers=agents, bounded=False)
    if controller.encoder.needs_references:  # the trial's own no-contact references, in the controller's gripper order
        controller.take_references([trial.load_reference(i + 1) for i in slots])
    plans = []
    with ControllerStep(controller) as step:
        for item, p, v in zip(frames, openings, velocities, strict=True):
            images = item.sub.load_images(item.record.index)
            planned = step([images[i] for i in slots], p[slots], v[slots]).plan_mm
            plans.append(planned[np.argsort(slots)])
    return TrialPredictions(
        trial=trial.name,
        weights=str(weights_path),
        kind=bundle.kind,
        agent_order=tuple(order),
        sub_trial=np.array([f.sub.index for f in frames]),
        frame=np.array([f.record.index for f in frames]),
        opening_mm=openings,
        velocity_mm_s=velocities,
        label_mm=labels,
        plan_mm=np.stack(plans),
        notes=tuple(notes),
    )


def _fed_velocities(frames: list[TrialFrame]) -> np.ndarray:
    """(F, agents) the velocity the controller is fed at each frame: of the commanded openings over the capture
    times, sub-trial by sub-trial, as training feeds it (`gripkit.control.feedback`)."""
    subs = list(dict.fromkeys(f.sub for f in frames))
    blocks = []
    for sub in subs:
        rows = [f.record for f in frames if f.sub is sub]
        blocks.append(command_velocity_mm_s(np.array([r.commanded_opening_mm for r in rows], dtype=float),
                                            np.array([r.sensor_timestamps_s for r in rows], dtype=float)))
    return np.concatenate(blocks) if blocks else np.zeros((0, 1))


def _targets_of(frames: list[TrialFrame], agents: int) -> np.ndarray:
    """(F, agents) the target of each of `trial_frames`' frames (they run sub-trial by sub-trial, in order)."""
    subs = list(dict.fromkeys(f.sub for f in frames))
    return np.concatenate([frame_targets_mm(s) for s in subs]) if subs else np.zeros((0, agents))


def bundle_agent_order(kind: str, card: dict[str, Any], recorded_rig: Any) -> tuple[list[int], list[str]]:
    """Which dataset agent feeds each of the bundle's agent slots, and notes on how that was decided.

    The sensors differ, so the order the bundle was trained with matters: its sensor serials decide where the
    trial's rig has them; otherwise its agent names ("agent 2", "agent 1") do; otherwise agents 1, 2.
    """
    agents = recorded_rig.get("agents") if isinstance(recorded_rig, dict) else None
    sensors = [a.get("sensor") if isinstance(a, dict) else None for a in agents] if isinstance(agents, list) else []
    recorded = [str(s.get("serial")) if isinstance(s, dict) else "None" for s in sensors]
    serials = [str(s) for s in card.get("sensor_serials") or []]
    notes: list[str] = []
    if serials and all(recorded.count(s) == 1 for s in serials):
        if kind != ControllerKind.TWO_AGENT:
            return list(AGENTS), notes
        order = [recorded.index(s) + 1 for s in serials]
        if sorted(order) == list(AGENTS):
            return order, notes
    if serials:
        notes.append(
            f"the weights were trained with sensors {', '.join(serials)}; this trial was recorded with "
            f"{', '.join(recorded) or 'unknown sensors'}"
        )
    if kind != ControllerKind.TWO_AGENT:
        return list(AGENTS), notes
    named = [re.search(r"(\d+)\s*$", str(name)) for name in card.get("agent_order") or []]
    order = [int(m.group(1)) for m in named if m]
    if sorted(order) == list(AGENTS):
        return order, notes
    notes.append(f"the weights' agent order {card.get('agent_order')!r} names no agents 1 and 2: using 1, 2")
    return list(AGENTS), notes
