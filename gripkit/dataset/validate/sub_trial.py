"""One sub-trial folder: its frames.json (or a killed run's journal), each frame's files, slip flags and clocks,
and its labels by the rule of its format version (`targets`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from gripkit.dataset import (
    COMPLETE_SUB,
    FRAMES_FILE,
    INTERRUPTED_SUB,
    JOURNAL_FILE,
    MAX_PAIRS,
    MIN_OPENING_STEPS,
    PARTIAL_SUB,
    FrameRecord,
    SubTrialKind,
    SubTrialStatus,
    complete_folder_name,
    read_journal,
)
from gripkit.dataset.labels import FramePhase, expected_slip, frame_slips
from gripkit.dataset.protocol import EMPTY_MATERIAL
from gripkit.dataset.validate.state import Checking, Folder, finite_number
from gripkit.dataset.validate.targets import (
    SubTrialLabels,
    folder_slip_opening_mm,
    interrupted_label_problems,
    label_problems,
)
from gripkit.errors import DataError
from gripkit.files.atomic import is_temporary


def check_sub_trial(ctx: Checking, path: Path, trial: dict[str, Any]) -> Folder | None:
    """Check one sub-trial folder; return (index, its `SubTrialKind`, active agent or None
    where unreadable), or None for an empty folder a kill left."""
    name = path.name
    kind = (SubTrialKind.COMPLETE if COMPLETE_SUB.match(name)
            else SubTrialKind.INTERRUPTED if INTERRUPTED_SUB.match(name) else SubTrialKind.PARTIAL)
    match = COMPLETE_SUB.match(name) or INTERRUPTED_SUB.match(name) or PARTIAL_SUB.match(name)
    index = int(match.group(1))  # type: ignore[union-attr]
    ctx.report.sub_trials += 1
    frames_path = path / FRAMES_FILE
    has_frames_json = frames_path.is_file()
    has_journal = (path / JOURNAL_FILE).is_file()

    if kind == SubTrialKind.COMPLETE or has_frames_json:
        meta = ctx.load(frames_path, "a sub-trial description")
        if meta is None:
            return index, kind, None
        raw_frames = meta.get("frames")
    else:
        try:
            header, records = read_journal(path / JOURNAL_FILE)
        except DataError as exc:
            ctx.problem(path / JOURNAL_FILE, str(exc).removeprefix(f"{path / JOURNAL_FILE}: "))
            return index, kind, None
        if header is None:
            ctx.note(path, "empty sub-trial folder of a killed collection; resuming removes it", settings=("resuming",))
            return None
        meta = {**header, "status": SubTrialStatus.INTERRUPTED.value, "labels_mm": None}
        raw_frames = [r.to_json() for r in records]
    if kind == SubTrialKind.COMPLETE and has_journal:
        ctx.problem(path / JOURNAL_FILE, "a complete sub-trial keeps no journal")

    status = meta.get("status")
    if kind == SubTrialKind.COMPLETE and status != SubTrialStatus.COMPLETE:
        ctx.problem(frames_path, f"status is {status!r} in a folder named as complete")
    elif kind == SubTrialKind.INTERRUPTED and status != SubTrialStatus.INTERRUPTED:
        ctx.problem(frames_path, f"status is {status!r} in a folder named as interrupted")
    if kind == SubTrialKind.PARTIAL and has_frames_json:
        ctx.note(path, "sub-trial killed while it was committed, frames.json written but not renamed into place; "
                 "resuming keeps it as interrupted, without labels", settings=("resuming",))
    elif kind == SubTrialKind.PARTIAL:
        ctx.note(path, "sub-trial in flight when the collection was killed; resuming keeps it as interrupted",
                 settings=("resuming",))
    elif kind == SubTrialKind.INTERRUPTED:
        ctx.note(path, f"interrupted sub-trial: {meta.get('interruption') or 'no reason recorded'}")

    if meta.get("sub_trial") != index:
        ctx.problem(frames_path, f"sub_trial is {meta.get('sub_trial')!r}, the folder says {index}")
    active = meta.get("active_agent")
    if isinstance(active, bool) or active not in ctx.agent_numbers():
        ctx.problem(frames_path, f"active_agent must be {ctx.agent_choice()}, got {active!r}")
        return index, kind, None
    stationary = 3 - active if ctx.agents == 2 else None
    if meta.get("stationary_agent", stationary) != stationary:
        ctx.problem(frames_path, f"stationary_agent must be {stationary}, got {meta.get('stationary_agent')!r}")

    records = _check_frames(ctx, path, raw_frames, trial, active, kind)
    if kind == SubTrialKind.COMPLETE:
        _check_labels(ctx, path, meta, raw_frames, records, trial, active, index)
    elif kind == SubTrialKind.INTERRUPTED:  # a partial folder's frames.json may be the commit's, labels and all
        for what in interrupted_label_problems(meta, ctx.version):
            ctx.problem(frames_path, what)
    return index, kind, active


def _check_labels(
    ctx: Checking, path: Path, meta: dict[str, Any], raw_frames: Any, records: list[FrameRecord],
    trial: dict[str, Any], active: int, index: int,
) -> None:
    if not isinstance(trial.get("material"), str):
        return  # trial.json is broken (reported on its own): which rule applies is unknown
    labels = SubTrialLabels(
        version=ctx.version, material=str(trial.get("material")), active_agent=active, agents=ctx.agents,
        imported=ctx.imported, trial_slip_opening_mm=trial.get("slip_opening_mm"), sub_trial=index,
    )
    for what in label_problems(meta, raw_frames if isinstance(raw_frames, list) else [], records, labels):
        ctx.problem(path / FRAMES_FILE, what)
    slip = folder_slip_opening_mm(meta, records, labels)
    if slip is not None and path.name != complete_folder_name(index, slip):
        ctx.problem(
            path,
            f"folder name does not match the active agent's label {slip:.2f} mm "
            f"(expected {complete_folder_name(index, slip)})",
        )


def _check_frames(
    ctx: Checking, path: Path, raw_frames: Any, trial: dict[str, Any], active: int, kind: str
) -> list[FrameRecord]:
    frames_path = path / FRAMES_FILE
    if not isinstance(raw_frames, list):
        ctx.problem(frames_path, "frames must be a list")
        return []
    records: list[FrameRecord] = []
    referenced: set[str] = {FRAMES_FILE, JOURNAL_FILE}
    material = str(trial.get("material"))
    known = isinstance(trial.get("material"), str)  # trial.json broken (reported on its own): empty or slip unknown
    slip_opening = trial.get("slip_opening_mm")
    for position, raw in enumerate(raw_frames):
        try:
            record = FrameRecord.from_json(raw)
        except (KeyError, TypeError, ValueError) as exc:
            ctx.problem(frames_path, f"frame {position} is malformed ({exc})")
            continue
        if record.agents != ctx.agents:
            ctx.problem(frames_path, f"frame {position} holds {record.agents} agent(s), the rig {ctx.agents}")
            continue
        if record.index != position:
            ctx.problem(frames_path, f"frame {position} has index {record.index}: indices run 0..count-1")
        files = raw.get("files")
        if files != list(record.files):
            ctx.problem(
                frames_path,
                f"frame {record.index}: files {files!r} do not match its sensors, measured openings and "
                f"index (expected {list(record.files)})",
            )
        if not all(math.isfinite(v) for v in record.measured_opening_mm):
            ctx.problem(frames_path, f"frame {record.index}: measured_opening_mm must be finite")
        elif ctx.version >= 3 and not ctx.imported:
            closing = material == EMPTY_MATERIAL
            if record.phase is None or (known and closing != (record.opening_phase is FramePhase.CLOSE)):
                ctx.problem(frames_path, f"frame {record.index}: phase {raw.get('phase')!r} in "
                            f"{'an empty' if closing else 'a slip'} sub-trial")
            for agent in ctx.agent_numbers():
                wanted = frame_slips(agent, active, record.opening_phase)
                if record.slip[agent - 1] != wanted:
                    ctx.problem(frames_path, f"frame {record.index}: slip[{agent}] is {record.slip[agent - 1]}, "
                                f"expected {wanted} (phase {record.opening_phase.value}, active agent {active})")
        elif finite_number(slip_opening) or material == EMPTY_MATERIAL:
            slip_opening = slip_opening if finite_number(slip_opening) else math.inf  # empty: nothing ever slips
            for agent in ctx.agent_numbers():
                wanted = expected_slip(material, agent, active, record.measured_opening_mm[agent - 1], slip_opening)
                if record.slip[agent - 1] != wanted:
                    ctx.problem(
                        frames_path,
                        f"frame {record.index}: slip[{agent}] is {record.slip[agent - 1]}, expected {wanted} "
                        f"(opening {record.measured_opening_mm[agent - 1]:.2f} mm, slippage opening "
                        f"{slip_opening:.2f} mm, active agent {active})",
                    )
        _check_clock(ctx, frames_path, record, records[-1] if records else None)
        for name in record.files:
            referenced.add(name)
            if (path / name).is_file():
                ctx.images.append(path / name)
            elif (path / name).exists():
                ctx.problem(path / name, f"not a regular file (frame {record.index} of {FRAMES_FILE}; not read)")
            else:
                ctx.problem(path / name, f"missing (frame {record.index} of {FRAMES_FILE})")
        records.append(record)
    ctx.report.pairs += len(records)
    wanted_pairs = len(raw_frames) if ctx.protocol is None else ctx.protocol.pairs_per_sub_trial
    steps = sum(r.opening_phase is FramePhase.OPEN for r in records)
    if kind != SubTrialKind.COMPLETE:
        pass
    elif ctx.version < 3 or material == EMPTY_MATERIAL or ctx.imported:
        if len(raw_frames) != wanted_pairs:
            ctx.problem(frames_path, f"a complete sub-trial has {wanted_pairs} frames, found {len(raw_frames)}")
    elif known and (steps < MIN_OPENING_STEPS or len(raw_frames) > MAX_PAIRS):
        ctx.problem(frames_path, f"a complete sub-trial has at least {MIN_OPENING_STEPS} opening steps and at most "
                    f"{MAX_PAIRS} frames, found {steps} in {len(raw_frames)}")
    for entry in sorted(path.iterdir()):
        if entry.name in referenced:
            continue
        if kind == SubTrialKind.PARTIAL and entry.suffix == ".png":
            ctx.note(entry, "image of the pair in flight when the collection was killed (not journalled)")
        elif is_temporary(entry.name):
            ctx.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
        else:
            ctx.problem(entry, f"not referenced by {FRAMES_FILE}")
    return records


def _check_clock(ctx: Checking, frames_path: Path, record: FrameRecord, before: FrameRecord | None) -> None:
    """Capture timestamps and counters never go backwards; a recording has them all (an import has none:
    its source did not record them, and they are never invented)."""
    for agent in ctx.agent_numbers():
        stamp, counter = record.sensor_timestamps_s[agent - 1], record.sensor_counters[agent - 1]
        if not ctx.imported and not (math.isfinite(stamp) and counter is not None):
            ctx.problem(frames_path, f"frame {record.index}: sensor {agent} timestamp or counter is missing")
        if before is None:
            continue
        if stamp < before.sensor_timestamps_s[agent - 1]:
            ctx.problem(frames_path, f"frame {record.index}: sensor {agent} timestamp goes backwards")
        previous = before.sensor_counters[agent - 1]
        if counter is not None and previous is not None and counter < previous:
            ctx.problem(frames_path, f"frame {record.index}: sensor {agent} counter goes backwards")
