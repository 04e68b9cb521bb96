"""What the sensors saw in each complete sub-trial, by the frame check (`collect.frame_check`) of every frame
against its trial's no-contact reference: a dead sensor must not pass as a grasp, and a grasp on nothing must
not pass as a slippage trial whose labels teach a controller that empty fingers slip.

- A dark, saturated, frozen or moved view is a problem of its own, per sub-trial, sensor and finding (the frames
  the check found and the first of them); so is a reference that is itself dark or saturated.
- A sub-trial in which no sensor shows contact in any frame is a problem, whatever the grippers' gOBJ said and
  whatever the preset: nothing was pressed against the gels.
- Else a gripper holds something when its gOBJ reported a stop on something or its sensor shows contact in some
  frame; one that does not is a problem, or a note for a material whose preset turns the grasp check off
  (nothing may confirm it at the grasp).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gripkit.dataset import FRAMES_FILE, TRIAL_FILE, SubTrialStatus, load_png, read_json_object, reference_file_name
from gripkit.dataset.frame_check import CONTACT_MIN_PX, FROZEN_RUN, FrameCheck, FrameChecker, FrameFinding
from gripkit.dataset.protocol import EMPTY_MATERIAL, load_materials
from gripkit.errors import DataError

CONTACT_STATES = ("contact_closing", "contact_opening")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Finding:
    """A problem (or a note) of the sensor check: where and what."""

    path: Path
    what: str
    problem: bool = True


def unconfirmed_materials() -> set[str]:
    """Materials whose preset turns the grasp check off (nothing can confirm them at the grasp)."""
    try:
        return {name for name, preset in load_materials().items() if not preset.grasp_check}
    except Exception:  # noqa: BLE001 - the built-in presets always load; validate must not fail on them
        return set()


def warn_about_sensors(trial_dir: Path, material: str) -> None:
    """Log a warning for each problem the sensor check finds in a trial of `material` just recorded (collect
    calls it where the preset turned the grasp check off, so that a grasp on nothing is said at once, not at
    validation)."""
    try:
        trial = read_json_object(trial_dir / TRIAL_FILE, "a trial description")
    except DataError as exc:
        log.warning("%s", exc, extra={"settings": exc.settings})
        return
    for finding in sensor_findings([(trial_dir, trial)], unconfirmed={material}):
        if finding.problem:
            log.warning("%s: %s; the dataset's validation reports it as a problem",
                        finding.path.relative_to(trial_dir.parent), finding.what,
                        extra={"settings": ("the dataset's validation",)})


def sensor_findings(
    trials: Iterable[tuple[Path, dict[str, Any]]], *, agents: int = 2, unconfirmed: set[str] | None = None
) -> list[Finding]:
    """The findings of every complete sub-trial of `trials` ((folder, trial.json) pairs), the frames decoded and
    checked on two threads; `unconfirmed`: the materials whose grasp check was off (the built-in presets' by
    default). Files that are missing or broken are skipped: the other checks report them."""
    unconfirmed = unconfirmed_materials() if unconfirmed is None else unconfirmed
    findings: list[Finding] = []
    jobs: list[_Job] = []
    for trial_dir, trial in trials:
        findings.extend(_prepare(trial_dir, trial, agents, jobs))
    with ThreadPoolExecutor(max_workers=2) as pool:
        for job, seen in zip(jobs, pool.map(_see, jobs), strict=True):
            findings.extend(_judge(job, seen, str(job.trial.get("material")) in unconfirmed))
    return findings


@dataclass(frozen=True)
class _Job:
    """One complete sub-trial to look at: its folder, its frame records, its trial and a checker per agent."""

    folder: Path
    frames: list[Any]
    trial: dict[str, Any]
    checkers: dict[int, FrameChecker]


Seen = dict[int, list[FrameCheck | None]]
"""Each agent's frame checks in a sub-trial, frame by frame (None where the image is missing or broken)."""


def _prepare(trial_dir: Path, trial: dict[str, Any], agents: int, jobs: list[_Job]) -> list[Finding]:
    """Add a job per complete sub-trial of the trial; return a problem for each reference that is itself no view
    of the gel (its agent's frames are then not checked: they would all say so)."""
    entries = trial.get("sub_trials")
    if not isinstance(entries, list):
        return []  # hand-edited: the other checks report it
    findings, checkers = [], {}
    for agent in range(1, agents + 1):
        path = trial_dir / reference_file_name(agent)
        reference = _image(path)
        if reference is None:
            continue
        checker = FrameChecker(reference)
        alone = checker.check(reference)
        if alone.finding.sensor_fault:
            findings.append(Finding(path, f"the no-contact reference is a {alone.describe()}"))
        else:
            checkers[agent] = checker
    for entry in entries:
        if not isinstance(entry, dict) or entry.get("status") != SubTrialStatus.COMPLETE or not checkers:
            continue
        folder = trial_dir / str(entry.get("folder"))
        try:
            frames = read_json_object(folder / FRAMES_FILE, "a sub-trial description")["frames"]
        except (DataError, KeyError):
            continue
        if isinstance(frames, list) and frames:
            jobs.append(_Job(folder, frames, trial, checkers))
    return findings


def _see(job: _Job) -> Seen:
    seen: Seen = {}
    for agent, checker in job.checkers.items():
        checks: list[FrameCheck | None] = []
        previous = None
        for frame in job.frames:
            try:
                image = _image(job.folder / str(frame["files"][agent - 1]))
            except (KeyError, IndexError, TypeError):
                image = None
            if image is not None and image.shape != checker.reference_shape:
                image = None  # another size than its reference: the image check reports it
            checks.append(None if image is None else checker.check(
                image, previous if previous is not None and previous.shape == image.shape else None))
            previous = image
        seen[agent] = checks
    return seen


def _judge(job: _Job, seen: Seen, unconfirmed: bool) -> list[Finding]:
    folder, frames, trial = job.folder, job.frames, job.trial
    findings: list[Finding] = []
    held: dict[int, tuple[bool, int]] = {}
    for agent, checks in seen.items():
        faults: dict[FrameFinding, list[int]] = {}
        for position, check in enumerate(checks):
            if check is not None and check.finding.sensor_fault and not _lone_duplicate(checks, position):
                faults.setdefault(check.finding, []).append(position)
        for finding, positions in faults.items():
            first = checks[positions[0]]
            assert first is not None
            name = str(frames[positions[0]]["files"][agent - 1])
            findings.append(Finding(folder, f"agent {agent} sensor: {len(positions)} of {len(checks)} frames "
                                            f"{finding.value} (first {name}: {first.describe()})"))
        if faults:
            continue  # what it shows cannot confirm or deny a grasp
        stopped = any(_object(frame, agent) in CONTACT_STATES for frame in frames)
        contact = any(c is not None and c.finding is FrameFinding.CONTACT for c in checks)
        held[agent] = (stopped or contact, max((c.changed_px for c in checks if c is not None), default=0))
    if trial.get("material") == EMPTY_MATERIAL:
        return findings
    nothing = not any(c is not None and c.finding is FrameFinding.CONTACT for checks in seen.values() for c in checks)
    if nothing and held:  # whatever the grippers said: a slip sub-trial is recorded on something pressed
        off = f" (the {trial.get('material')} preset's grasp check is off, so collect could not refuse it)"
        findings.append(Finding(folder, f"no sensor shows contact in any of its {len(frames)} frames: was "
                                        f"anything held?{off if unconfirmed else ''}"))
        return findings
    for agent, (holding, largest) in held.items():
        if not holding:
            what = (f"no frame shows contact on agent {agent} (no gOBJ stop; at most {largest} px changed "
                    f"against the reference, {CONTACT_MIN_PX} needed): was anything held?")
            if unconfirmed:
                what += f" ({trial.get('material')} cannot be confirmed)"
            findings.append(Finding(folder, what, problem=not unconfirmed))
    return findings


def _lone_duplicate(checks: list[FrameCheck | None], position: int) -> bool:
    """A FROZEN frame outside a run of FROZEN_RUN: a frame delivered twice, not a stalled camera."""
    def frozen(at: int) -> bool:
        check = checks[at] if 0 <= at < len(checks) else None
        return check is not None and check.finding is FrameFinding.FROZEN

    if not frozen(position):
        return False
    start = end = position
    while frozen(start - 1):
        start -= 1
    while frozen(end + 1):
        end += 1
    return end - start + 1 < FROZEN_RUN


def _object(frame: Any, agent: int) -> Any:
    try:
        return frame["object"][agent - 1]
    except (KeyError, IndexError, TypeError):
        return None


def _image(path: Path) -> Any:
    """The RGB image, read by the dataset's bounded decoder; None if it is missing or broken (reported elsewhere)."""
    try:
        return load_png(path)
    except DataError:
        return None
