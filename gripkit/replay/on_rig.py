"""The recorded commanded openings sent to both grippers frame by frame, clamped to the rig's limits whatever the
file says, with fresh frames from both sensors written beside the recorded ones."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from gripkit.dataset import FrameRecord, Trial, encode_png, rig_difference, write_atomic
from gripkit.drivers.base import Rig
from gripkit.errors import UsageError
from gripkit.guard import guarded
from gripkit.replay.frames import AGENTS, TrialFrame, trial_frames
from gripkit.replay.rig_result import ReplayedFrame, ReplayProgress, RigReplayResult

REPLAY_FILE = "replay.json"


def replay_on_rig(
    trial: Trial, rig: Rig, out_dir: Path, *, progress: ReplayProgress | None = None, force: bool = False
) -> RigReplayResult:
    """Drive both grippers through the trial's recorded commands and record fresh frames for comparison.

    Speeds, force, settle times and time-outs are the recording's protocol's (grasp speed into the first
    frame, return speed into each later sub-trial, step speed within one), each clamped to the rig's limits.
    The rig ends in its safe state; on Ctrl-C or a fault it is put there at once and the error says so. The
    rig stays open: it is the caller's to close. An earlier replay in `out_dir` is overwritten only with `force`.
    """
    out_dir = Path(out_dir)
    check_replayable_on_rig(trial)
    check_replay_out_dir(trial, out_dir, force=force)
    frames = trial_frames(trial)
    if not frames:
        raise UsageError(f"{trial.path}: no recorded frames to replay")
    motion = trial.dataset.protocol.motion
    notes = []
    difference = rig_difference(trial.dataset.meta.get("rig"), rig.describe())
    if difference:
        notes.append(f"this rig differs from the recording: {difference}")
    replayed: list[ReplayedFrame] = []

    def where() -> str:
        at = frames[len(replayed)] if len(replayed) < len(frames) else frames[-1]
        return f"at sub-trial {at.sub.index} frame {at.record.index} ({len(replayed)} of {len(frames)} replayed)"

    with guarded(rig, f"replay of {trial.name}", where=where, note=f"frames so far in {out_dir}"):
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
    problems = rig.go_safe()
    clamped_count = sum(sum(f.clamped) for f in replayed)
    if clamped_count:
        notes.append(f"{clamped_count} recorded command(s) lay outside the rig's limits and were clamped")
    notes.extend(problems)
    result = RigReplayResult(trial.name, out_dir, bool(rig.describe()["simulated"]), replayed, tuple(notes))
    write_atomic(out_dir / REPLAY_FILE, (json.dumps(result.to_json(), indent=1, allow_nan=False) + "\n").encode())
    return result


def check_replayable_on_rig(trial: Trial) -> None:
    """Only a recording of this rig's routine can be driven again: an import has no protocol (speeds, settle
    times) and may have one gripper where the rig has two."""
    dataset = trial.dataset
    if dataset.source is not None:
        raise UsageError(
            f"{dataset.root} was imported ({dataset.source}): it has no recorded commands or protocol to replay on "
            "a rig; replaying it off the rig summarises and plots it", settings=("replaying it off the rig",)
        )
    if dataset.agents != len(AGENTS):
        raise UsageError(f"{dataset.root} records {dataset.agents} agent(s); the rig has {len(AGENTS)}")


def check_replay_out_dir(trial: Trial, out_dir: Path, *, force: bool = False) -> None:
    """Fresh frames never go inside the dataset (the writer is the only code that writes there), an earlier
    replay's frames (a rig session's worth) are not overwritten unless `force`, and the folder is created now, so
    that one that cannot be is refused before any gripper moves."""
    root = trial.dataset.root.resolve()
    target = out_dir.resolve()
    if target == root or root in target.parents:
        raise UsageError(f"replay output {out_dir} lies inside the dataset {trial.dataset.root}: choose another")
    if target.exists() and not target.is_dir():
        raise UsageError(f"replay output {out_dir} exists and is not a folder")
    earlier = _earlier_replay(out_dir)
    if earlier is not None and not force:
        raise UsageError(f"replay output {out_dir} already holds a replay ({earlier}): choose another output "
                         "folder, or overwrite it", settings=("another output folder", "overwrite it"))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"replay output {out_dir} cannot be created: {exc.strerror or exc}") from None


def _earlier_replay(out_dir: Path) -> Path | None:
    """A file an earlier replay wrote in `out_dir` (its summary, fresh frames or sheets), if there is one."""
    if not out_dir.is_dir():
        return None
    candidates = [out_dir / REPLAY_FILE] if (out_dir / REPLAY_FILE).exists() else []
    candidates += [*out_dir.glob("*/*_replay.png"), *out_dir.glob("*/compare_f*.png")]
    return candidates[0] if candidates else None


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
