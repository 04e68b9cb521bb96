"""Look back at a recorded trial: summarise it, run a controller over its frames, replay it on a rig.

Three pieces, each callable from Python exactly as `gripkit replay` calls them:

* `replay_summary` — per sub-trial what a lab checks first: labels, opening ranges, slip frames, frame timing
  and dropped frames (counter gaps: frames the sensor delivered that nobody recorded).
* `predict_over_trial` — every frame through a weights bundle's encoder and MPC, as training sees it: the
  images in the bundle's agent order, p = measured openings, v = recorded velocities, and the controller's
  predicted target per agent = its last planned opening p_N, against each frame's target by the rule of
  `gripkit.collect.labels` (whatever the format version). The plan is the unconstrained layer (the one
  training fits); a single-agent bundle runs on each gripper alone.
* `replay_on_rig` — the recorded commanded openings sent to both grippers frame by frame, clamped to the
  rig's limits whatever the file says, with fresh frames from both sensors written beside the recorded ones.

`plot_trial` draws all of it on one time axis (the bi-manual paper's per-object figure).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .collect.dataset import FRAMES_FILE, FrameRecord, SubTrial, Trial, encode_png, rig_difference, write_atomic
from .drivers.base import Rig
from .errors import DataError, GripkitError, Interrupted, UsageError

AGENTS = (1, 2)
"""The rig's agents; a one-sensor dataset (an import) has agent 1 only: see `_agents`."""
REPLAY_FILE = "replay.json"


# ---- the summary --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SubTrialSummary:
    """One sub-trial at a glance; tuples hold one value per agent (agent 1, agent 2)."""

    index: int
    folder: str
    active_agent: int | None
    status: str
    pairs: int
    label_mm: tuple[float, ...] | None
    """The sub-trial's label by the rule: S for every agent; None where there is none (interrupted, empty)."""
    opening_range_mm: tuple[tuple[float, float] | None, ...] | None
    """(min, max) measured opening of each gripper over the sub-trial's frames that have one (None: none has)."""
    slip_frames: tuple[int, ...]
    frame_spacing_median_s: float | None
    frame_spacing_max_s: float | None
    """Spacing of consecutive sensor timestamps, all sensors pooled (None where none were recorded)."""
    dropped_frames: tuple[int | None, ...]
    """Counter gaps per sensor (None where the counters were not recorded)."""

    def to_json(self) -> dict[str, Any]:
        ranges = self.opening_range_mm
        return {
            "index": self.index,
            "folder": self.folder,
            "active_agent": self.active_agent,
            "status": self.status,
            "pairs": self.pairs,
            "label_mm": [_number(v) for v in self.label_mm] if self.label_mm else None,
            "opening_range_mm": [list(r) if r else None for r in ranges] if ranges else None,
            "slip_frames": list(self.slip_frames),
            "frame_spacing_median_s": self.frame_spacing_median_s,
            "frame_spacing_max_s": self.frame_spacing_max_s,
            "dropped_frames": list(self.dropped_frames),
        }


def replay_summary(trial: Trial) -> list[SubTrialSummary]:
    """Every sub-trial of `trial` (complete, interrupted, in flight), by index."""
    return [_summarise(sub) for sub in trial.sub_trials()]


def _summarise(sub: SubTrial) -> SubTrialSummary:
    frames = sub.frames
    agents = range(sub.agents)
    openings = np.array([f.measured_opening_mm for f in frames], dtype=float).reshape(-1, sub.agents)
    spacing = np.concatenate([_finite(np.diff([f.sensor_timestamps_s[i] for f in frames])) for i in agents])
    return SubTrialSummary(
        index=sub.index,
        folder=sub.folder,
        active_agent=sub.active_agent,
        status=sub.status,
        pairs=len(frames),
        label_mm=sub.labels_mm,
        opening_range_mm=_ranges(openings) if frames else None,
        slip_frames=tuple(sum(f.slip[i] for f in frames) for i in agents),
        frame_spacing_median_s=float(np.median(spacing)) if spacing.size else None,
        frame_spacing_max_s=float(spacing.max()) if spacing.size else None,
        dropped_frames=tuple(_counter_gaps(frames, i) for i in agents),
    )


def _ranges(openings: np.ndarray) -> tuple[tuple[float, float] | None, ...]:
    """(min, max) per gripper over the finite openings (a frame without a measured opening is skipped)."""
    ranges = []
    for column in openings.T:
        finite = _finite(column)
        ranges.append((float(finite.min()), float(finite.max())) if finite.size else None)
    return tuple(ranges)


def _counter_gaps(frames: list[FrameRecord], sensor: int) -> int | None:
    counters = [f.sensor_counters[sensor] for f in frames]
    if any(c is None for c in counters):
        return None  # not recorded (an imported dataset): unknown, not zero
    return int(sum(max(0, b - a - 1) for a, b in zip(counters, counters[1:], strict=False)))  # type: ignore[operator]


def _targets_of(frames: list[TrialFrame], agents: int) -> np.ndarray:
    """(F, agents) the target of each of `trial_frames`' frames (they run sub-trial by sub-trial, in order)."""
    subs = list(dict.fromkeys(f.sub for f in frames))
    return np.concatenate([frame_targets_mm(s) for s in subs]) if subs else np.zeros((0, agents))


def _agents(trial: Trial) -> tuple[int, ...]:
    """The dataset's agents: (1, 2) on this rig, (1,) for a one-sensor import."""
    return tuple(range(1, trial.dataset.agents + 1))


def frame_targets_mm(sub: SubTrial) -> np.ndarray:
    """(F, agents) each frame's target by the rule; NaN where the sub-trial has none (interrupted)."""
    targets = sub.targets_mm
    return np.full((len(sub.frames), sub.agents), math.nan) if targets is None else targets


def _finite(values: Any) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    return array[np.isfinite(array)]


# ---- the frames of a trial on one time axis ----------------------------------------------------------------


@dataclass(frozen=True)
class TrialFrame:
    """One recorded pair, located in its sub-trial."""

    sub: SubTrial
    record: FrameRecord


def trial_frames(trial: Trial) -> list[TrialFrame]:
    """All recorded pairs of the trial in order: sub-trial by sub-trial, frame by frame."""
    return [TrialFrame(sub, record) for sub in trial.sub_trials() for record in sub.frames]


# ---- predictions --------------------------------------------------------------------------------------------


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
    """(F, A) recorded velocities, the v fed to the MPC."""
    label_mm: np.ndarray
    """(F, A) each frame's target by the rule of `gripkit.collect.labels` (NaN where a sub-trial has none)."""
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
                    "mean_abs_error_mm": [_finite_mean(errors[:, i]) for i in range(errors.shape[1])],
                    "last_target_mm": [_number(v) for v in self.target_mm[mask][-1]],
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
                    "opening_mm": [_number(v) for v in self.opening_mm[k]],
                    "label_mm": [_number(v) for v in self.label_mm[k]],
                    "target_mm": [_number(v) for v in self.target_mm[k]],
                    "error_mm": [_number(v) for v in self.error_mm[k]],
                }
                for k in range(len(self.sub_trial))
            ],
        }


def predict_over_trial(trial: Trial, weights_path: Path) -> TrialPredictions:
    """Encode and plan every frame of `trial` with the bundle at `weights_path` (checked on load)."""
    from .control.encoder import TactileEncoder
    from .control.mpc import TactileMPC
    from .control.weights import load_weights

    bundle = load_weights(weights_path)
    mpc = TactileMPC(bundle)
    encoder = TactileEncoder.from_bundle(bundle)
    frames = trial_frames(trial)
    if not frames:
        raise UsageError(f"{trial.path}: no recorded frames to run the controller over")
    agents = trial.dataset.agents
    if agents == 1 and mpc.agents == 2:
        raise UsageError(
            f"{weights_path} is a two-agent controller and {trial.dataset.root} records one sensor: "
            "run single-agent weights over it"
        )
    if agents == 1:
        order, notes = [1], []
    else:
        order, notes = bundle_agent_order(bundle.kind, bundle.model_card, trial.dataset.meta.get("rig"))
    slots = [a - 1 for a in order]
    openings = np.array([f.record.measured_opening_mm for f in frames], dtype=float)
    for item, row in zip(frames, openings, strict=True):
        if not np.isfinite(row).all():
            raise DataError(f"{item.sub.path / FRAMES_FILE}: frame {item.record.index} has no measured opening")
    velocities = np.array([f.record.velocity_mm_s for f in frames], dtype=float)
    missing = int((~np.isfinite(velocities)).sum())
    if missing:
        notes.append(f"{missing} recorded velocities are null: taken as 0 mm/s")
        velocities = np.where(np.isfinite(velocities), velocities, 0.0)
    labels = _targets_of(frames, agents)
    embeddings = []
    for item in frames:
        images = item.sub.load_images(item.record.index)
        if mpc.agents == 2:
            embeddings.append(encoder.encode([images[i] for i in slots]))
        else:
            embeddings.append(encoder.encode_batch(list(images)))
    f = np.stack(embeddings)  # (F, A, M): bundle order for two agents, dataset order for one
    count = len(frames)
    if mpc.agents == 2:
        plan = mpc.plan(f, openings[:, slots], velocities[:, slots])
        plan = plan[:, np.argsort(slots)]
    else:
        plan = mpc.plan(f.reshape(count * agents, 1, -1), openings.reshape(-1, 1), velocities.reshape(-1, 1))
        plan = plan.reshape(count, agents, -1)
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
        plan_mm=plan,
        notes=tuple(notes),
    )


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
        if kind != "two-agent":
            return list(AGENTS), notes
        order = [recorded.index(s) + 1 for s in serials]
        if sorted(order) == list(AGENTS):
            return order, notes
    if serials:
        notes.append(
            f"the weights were trained with sensors {', '.join(serials)}; this trial was recorded with "
            f"{', '.join(recorded) or 'unknown sensors'}"
        )
    if kind != "two-agent":
        return list(AGENTS), notes
    named = [re.search(r"(\d+)\s*$", str(name)) for name in card.get("agent_order") or []]
    order = [int(m.group(1)) for m in named if m]
    if sorted(order) == list(AGENTS):
        return order, notes
    notes.append(f"the weights' agent order {card.get('agent_order')!r} names no agents 1 and 2: using 1, 2")
    return list(AGENTS), notes


# ---- replay on a rig ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplayedFrame:
    """One recorded frame driven again on the rig; pairs are (agent 1, agent 2)."""

    sub_trial: int
    frame: int
    commanded_mm: tuple[float, float]
    """What was sent: the recorded command (or the recorded opening where none was), clamped to the limits."""
    clamped: tuple[bool, bool]
    recorded_opening_mm: tuple[float, float]
    opening_mm: tuple[float, float]
    pixel_difference: tuple[float, float]
    """Mean absolute difference of fresh and recorded image, per sensor (0..255 per channel)."""
    files: tuple[str, str, str]
    """Fresh sensor 1, fresh sensor 2, side-by-side comparison, relative to the output folder."""

    @property
    def opening_error_mm(self) -> tuple[float, float]:
        """Replayed minus recorded measured opening."""
        return (self.opening_mm[0] - self.recorded_opening_mm[0], self.opening_mm[1] - self.recorded_opening_mm[1])

    def to_json(self) -> dict[str, Any]:
        return {
            "sub_trial": self.sub_trial,
            "frame": self.frame,
            "commanded_mm": [_number(v) for v in self.commanded_mm],
            "clamped": list(self.clamped),
            "recorded_opening_mm": [_number(v) for v in self.recorded_opening_mm],
            "opening_mm": [_number(v) for v in self.opening_mm],
            "opening_error_mm": [_number(v) for v in self.opening_error_mm],
            "pixel_difference": [_number(v) for v in self.pixel_difference],
            "files": list(self.files),
        }


@dataclass(frozen=True)
class RigReplayResult:
    """Every replayed frame and where its images went."""

    trial: str
    out_dir: Path
    simulated: bool
    frames: list[ReplayedFrame] = field(default_factory=list)
    notes: tuple[str, ...] = ()

    def stats(self) -> dict[str, Any]:
        """Max |opening error| and mean pixel difference per agent, and how many commands were clamped."""
        errors = np.abs(np.array([f.opening_error_mm for f in self.frames], dtype=float).reshape(-1, 2))
        pixels = np.array([f.pixel_difference for f in self.frames], dtype=float).reshape(-1, 2)
        empty = not self.frames
        return {
            "frames": len(self.frames),
            "max_abs_opening_error_mm": [None if empty else _number(errors[:, i].max()) for i in (0, 1)],
            "mean_pixel_difference": [None if empty else _number(pixels[:, i].mean()) for i in (0, 1)],
            "clamped_commands": sum(sum(f.clamped) for f in self.frames),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "trial": self.trial,
            "out_dir": str(self.out_dir),
            "simulated": self.simulated,
            "notes": list(self.notes),
            **self.stats(),
            "per_frame": [f.to_json() for f in self.frames],
        }


ReplayProgress = Callable[[int, int, ReplayedFrame], None]
"""Called after each replayed frame with (frames done, frames in the trial, the frame)."""


def replay_on_rig(
    trial: Trial, rig: Rig, out_dir: Path, *, progress: ReplayProgress | None = None
) -> RigReplayResult:
    """Drive both grippers through the trial's recorded commands and record fresh frames for comparison.

    Speeds, force, settle times and time-outs are the recording's protocol's (grasp speed into the first
    frame, return speed into each later sub-trial, step speed within one), each clamped to the rig's limits.
    The rig ends in its safe state; on Ctrl-C or a fault it is put there at once and the error says so. The
    rig stays open: it is the caller's to close.
    """
    out_dir = Path(out_dir)
    check_replayable_on_rig(trial)
    check_replay_out_dir(trial, out_dir)
    frames = trial_frames(trial)
    if not frames:
        raise UsageError(f"{trial.path}: no recorded frames to replay")
    motion = trial.dataset.protocol.motion
    notes = []
    difference = rig_difference(trial.dataset.meta.get("rig"), rig.describe())
    if difference:
        notes.append(f"this rig differs from the recording: {difference}")
    replayed: list[ReplayedFrame] = []
    try:
        counters = [sensor.read_latest(motion.frame_timeout_s).counter for sensor in rig.sensors]
        for number, item in enumerate(frames):
            if number == 0:
                speed, settle = motion.grasp_speed_mm_s, motion.settle_after_grasp_s
            elif item.sub is not frames[number - 1].sub:
                speed, settle = motion.return_speed_mm_s, motion.settle_between_sub_trials_s
            else:
                speed, settle = motion.step_speed_mm_s, motion.settle_after_step_s
            sent, clamped = _command_both(rig, item.record, speed, motion.force_pct)
            for gripper in rig.grippers:
                gripper.wait_motion(motion.move_timeout_s)
            rig.clock.sleep(settle)
            shots = []
            for i, sensor in enumerate(rig.sensors):
                shot = sensor.read_next(counters[i], motion.frame_timeout_s)
                counters[i] = shot.counter
                shots.append(shot.image)
            openings = tuple(g.status().opening_mm for g in rig.grippers)
            recorded = item.sub.load_images(item.record.index)
            files, pixels = _write_comparison(out_dir, item, recorded, shots)
            replayed.append(
                ReplayedFrame(
                    sub_trial=item.sub.index,
                    frame=item.record.index,
                    commanded_mm=sent,
                    clamped=clamped,
                    recorded_opening_mm=item.record.measured_opening_mm,
                    opening_mm=openings,  # type: ignore[arg-type]
                    pixel_difference=pixels,
                    files=files,
                )
            )
            if progress is not None:
                progress(len(replayed), len(frames), replayed[-1])
    except KeyboardInterrupt:
        safe = _safe_state_text(rig)
        raise Interrupted(
            f"replay of {trial.name} stopped by the user after {len(replayed)} frame(s); {safe}; "
            f"frames so far in {out_dir}"
        ) from None
    except GripkitError as exc:
        where = frames[len(replayed)] if len(replayed) < len(frames) else frames[-1]
        exc.args = (
            f"replay of {trial.name} stopped at sub-trial {where.sub.index} frame {where.record.index} "
            f"({len(replayed)} of {len(frames)} replayed): {exc}; {_safe_state_text(rig)}",
        )
        raise
    except BaseException:
        rig.go_safe()
        raise
    problems = rig.go_safe()
    clamped_count = sum(sum(f.clamped) for f in replayed)
    if clamped_count:
        notes.append(f"{clamped_count} recorded command(s) lay outside the rig's limits and were clamped")
    notes.extend(problems)
    result = RigReplayResult(trial.name, out_dir, rig.simulated, replayed, tuple(notes))
    write_atomic(out_dir / REPLAY_FILE, (json.dumps(result.to_json(), indent=1, allow_nan=False) + "\n").encode())
    return result


def check_replayable_on_rig(trial: Trial) -> None:
    """Only a recording of this rig's routine can be driven again: an import has no protocol (speeds, settle
    times) and may have one gripper where the rig has two."""
    dataset = trial.dataset
    if dataset.source is not None:
        raise UsageError(
            f"{dataset.root} was imported ({dataset.source}): it has no recorded commands or protocol to replay on "
            "a rig (replay without --on-rig summarises and plots it)"
        )
    if dataset.agents != len(AGENTS):
        raise UsageError(f"{dataset.root} records {dataset.agents} agent(s); the rig has {len(AGENTS)}")


def check_replay_out_dir(trial: Trial, out_dir: Path) -> None:
    """Fresh frames never go inside the dataset (the writer is the only code that writes there), and the folder
    is created now, so that one that cannot be is refused before any gripper moves."""
    root = trial.dataset.root.resolve()
    target = out_dir.resolve()
    if target == root or root in target.parents:
        raise UsageError(f"replay output {out_dir} lies inside the dataset {trial.dataset.root}: choose another")
    if target.exists() and not target.is_dir():
        raise UsageError(f"replay output {out_dir} exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"replay output {out_dir} cannot be created: {exc.strerror or exc}") from None


def _command_both(
    rig: Rig, record: FrameRecord, speed_mm_s: float, force_pct: float
) -> tuple[tuple[float, float], tuple[bool, bool]]:
    """Send each gripper its recorded command (its recorded opening where none was given), inside its limits."""
    sent, clamped = [], []
    for i, gripper in enumerate(rig.grippers):
        wanted = record.commanded_opening_mm[i]
        if not math.isfinite(wanted):
            wanted = record.measured_opening_mm[i]
        limits = gripper.limits
        target = limits.clamp_opening(wanted)
        gripper.move(
            target,
            speed_mm_s=min(speed_mm_s, limits.max_speed_mm_s),
            force_pct=min(force_pct, limits.max_force_pct),
        )
        sent.append(target)
        clamped.append(target != wanted)
    return (sent[0], sent[1]), (clamped[0], clamped[1])


def _write_comparison(
    out_dir: Path, item: TrialFrame, recorded: tuple[np.ndarray, np.ndarray], fresh: list[np.ndarray]
) -> tuple[tuple[str, str, str], tuple[float, float]]:
    """Write both fresh frames and a recorded | fresh sheet (one row per sensor); return names and differences."""
    folder = out_dir / item.sub.folder
    folder.mkdir(parents=True, exist_ok=True)
    names = [f"{item.sub.folder}/{agent}_f{item.record.index:02d}_replay.png" for agent in AGENTS]
    rows, differences = [], []
    for name, old, new in zip(names, recorded, fresh, strict=True):
        write_atomic(out_dir / name, encode_png(new))
        if new.shape != old.shape:  # another sensor or frame size: compare at the recorded size
            new = cv2.resize(new, (old.shape[1], old.shape[0]), interpolation=cv2.INTER_AREA)
        differences.append(float(np.abs(new.astype(np.int16) - old.astype(np.int16)).mean()))
        rows.append(np.hstack([old, np.full((old.shape[0], 4, 3), 255, np.uint8), new]))
    width = max(r.shape[1] for r in rows)
    sheet = np.vstack([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows])
    compare = f"{item.sub.folder}/compare_f{item.record.index:02d}.png"
    write_atomic(out_dir / compare, encode_png(sheet))
    return (names[0], names[1], compare), (differences[0], differences[1])


def _safe_state_text(rig: Rig) -> str:
    problems = rig.go_safe()
    if problems:
        return "; ".join(problems)
    return f"grippers put in the '{rig.safe_state.value}' safe state"


def _finite_mean(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def _number(value: Any) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None
