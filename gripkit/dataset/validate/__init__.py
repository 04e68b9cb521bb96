"""Checks a dataset folder against its layout contract (see `gripkit.dataset`) and its protocol.

Every finding names the file or folder (relative to the dataset root) and what is wrong with it. Interrupted
data (a Ctrl-C, a fault, a full disk, a killed run's leftovers) is reported as a note, not a problem: a dataset
written by a killed collection validates clean.

This module checks the dataset as a whole (dataset.json, the root's entries, the trial index, the alternation of
the first active agent); one trial is `trial`'s, one sub-trial `sub_trial`'s, the images `images`',
the contact check `contact`'s; the findings and shared facts live in `state`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from gripkit.dataset import (
    DATASET_FILE,
    FORMAT,
    LOCK_FILE,
    PARTIAL_TRIAL,
    READABLE_VERSIONS,
    TRIAL_FILE,
    TRIAL_NAME,
    TrialStatus,
    trial_folder_name,
)
from gripkit.dataset.links import links_leaving
from gripkit.dataset.lock import refuse_while_written
from gripkit.dataset.protocol import Protocol
from gripkit.dataset.validate.contact import sensor_findings
from gripkit.dataset.validate.images import check_images
from gripkit.dataset.validate.state import Checking, Problem, Report
from gripkit.dataset.validate.trial import TrialSummary, check_trial
from gripkit.errors import ConfigError, DataError, UsageError
from gripkit.files.atomic import is_temporary

__all__ = ["Problem", "Report", "check_dataset", "validate_dataset"]


def validate_dataset(root: Path) -> list[Problem]:
    """Every problem of the dataset at `root` (empty when it is consistent); missing root → `DataError`."""
    return check_dataset(root).problems


def check_dataset(root: Path, *, progress: Callable[[int, int], None] | None = None) -> Report:
    """Problems and notes of the dataset at `root`; a missing folder, one without dataset.json or one a collection
    is writing is a `DataError`.
    `progress(done, total)` follows the images as they are decoded (the slow part)."""
    root = Path(root)
    if not root.is_dir():
        if root.is_file() and root.suffix in (".h5", ".hdf5"):
            raise UsageError(f"{root}: a pack, not a dataset folder (a pack is made of a validated folder; "
                            "validate, pack and export read the folder; info, replay, view and train read either)")
        raise DataError(f"{root}: no such dataset folder")
    if not (root / DATASET_FILE).is_file():
        raise DataError(f"{root}: not a gripkit dataset (no {DATASET_FILE})")
    refuse_while_written(root, "validate")  # its files in flight are not problems
    ctx = Checking(root)
    ctx.progress = progress
    return _run(ctx)


def _run(ctx: Checking) -> Report:
    for link, target in links_leaving(ctx.root):  # before anything is read through one
        ctx.problem(link, f"symbolic link to {target}, outside the dataset folder (not followed)")
    if ctx.report.problems:
        return ctx.report
    meta = _check_dataset_json(ctx)
    if meta is not None:
        summaries = _check_root_entries(ctx)
        _check_index(ctx, meta, summaries)
        _check_alternation(ctx, summaries)
        check_images(ctx)
        _check_contact(ctx)
    return ctx.report


def _check_contact(ctx: Checking) -> None:
    """What the sensors saw in the complete sub-trials (`contact`): dead, blinded, stalled or moved
    views, and grippers that held nothing. An import has no reference frames to check against."""
    if ctx.imported:
        return
    trials = [(ctx.root / name, meta) for name, meta in sorted(ctx.trial_meta.items())]
    for finding in sensor_findings(trials, agents=ctx.agents):
        (ctx.problem if finding.problem else ctx.note)(finding.path, finding.what)


def _check_dataset_json(ctx: Checking) -> dict[str, Any] | None:
    path = ctx.root / DATASET_FILE
    meta = ctx.load(path, "a dataset description")
    if meta is None:
        return None
    if meta.get("format") != FORMAT:
        ctx.problem(path, f"format is {meta.get('format')!r}, expected {FORMAT!r}")
        return None
    version = meta.get("version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        readable = ", ".join(str(v) for v in READABLE_VERSIONS[:-1]) + f" and {READABLE_VERSIONS[-1]}"
        ctx.problem(path, f"version is {version!r}, this gripkit reads versions {readable}")
        return None
    ctx.version = int(version)
    if not isinstance(meta.get("created"), str):
        ctx.problem(path, "created must be an ISO UTC time")
    rig = meta.get("rig")
    agents = rig.get("agents") if isinstance(rig, dict) else None
    ctx.imported = meta.get("source") is not None
    if ctx.imported:
        return _check_imported(ctx, path, meta, agents)
    if not isinstance(agents, list) or len(agents) != 2:
        ctx.problem(path, "rig must describe two agents (Rig.describe())")
    try:
        ctx.protocol = Protocol.from_dict(meta.get("protocol"), "protocol")
    except ConfigError as exc:
        ctx.problem(path, f"unusable protocol: {exc}")
        return None
    if meta.get("protocol_sha256") != ctx.protocol.sha256:
        ctx.problem(path, "protocol_sha256 does not match the recorded protocol (edited by hand?)")
    if not isinstance(meta.get("trials"), list):
        ctx.problem(path, "trials must be a list")
        return None
    return meta


def _check_imported(ctx: Checking, path: Path, meta: dict[str, Any], agents: Any) -> dict[str, Any] | None:
    """An imported dataset: no protocol to check against; one or two agents."""
    if not isinstance(meta.get("source"), str) or not meta["source"]:
        ctx.problem(path, f"source must name where the dataset was imported from, got {meta.get('source')!r}")
    if ctx.version < 2:
        ctx.problem(path, f"an imported dataset is format 2, got version {ctx.version}")
    if not isinstance(agents, list) or len(agents) not in (1, 2):
        ctx.problem(path, "rig must describe one or two agents")
        return None
    ctx.agents = len(agents)
    if not isinstance(meta.get("trials"), list):
        ctx.problem(path, "trials must be a list")
        return None
    return meta


def _check_root_entries(ctx: Checking) -> dict[str, TrialSummary]:
    summaries: dict[str, TrialSummary] = {}
    for entry in sorted(ctx.root.iterdir()):
        name = entry.name
        if name in (DATASET_FILE, LOCK_FILE):
            continue
        if TRIAL_NAME.match(name) and entry.is_dir():
            summary = check_trial(ctx, entry)
            if summary is not None:
                summaries[name] = summary
        elif PARTIAL_TRIAL.match(name) and entry.is_dir():
            ctx.note(entry, "a trial being created when the collection was killed; resuming finalises it",
                     settings=("resuming",))
        elif is_temporary(name):
            ctx.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
        else:
            ctx.problem(entry, "unexpected entry: not part of the dataset layout")
    return summaries


def _check_index(ctx: Checking, meta: dict[str, Any], summaries: dict[str, TrialSummary]) -> None:
    path = ctx.root / DATASET_FILE
    seen: set[str] = set()
    for position, entry in enumerate(meta["trials"]):
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            ctx.problem(path, f"trials[{position}] must be an object with a name")
            continue
        name = entry["name"]
        if name in seen:
            ctx.problem(path, f"{name} is listed twice in the trial index")
        seen.add(name)
        trial_path = ctx.root / name
        if not TRIAL_NAME.match(name) or not trial_path.is_dir():
            ctx.problem(path, f"the trial index lists {name} but there is no folder {name}/")
            continue
        trial = ctx.trial_meta.get(name)
        if trial is None:
            continue
        expected = {
            "material": trial.get("material"),
            "status": trial.get("status"),
            "sub_trials": len(trial["sub_trials"]) if isinstance(trial.get("sub_trials"), list) else None,
        }
        for key, value in expected.items():
            if entry.get(key) != value:
                ctx.problem(path, f"index entry {name}: {key} is {entry.get(key)!r}, {TRIAL_FILE} says {value!r}")
    for name in sorted(set(summaries) - seen):
        ctx.note(ctx.root / name, "not in the trial index yet: the collection was killed; resuming adds it",
                 settings=("resuming",))


def _check_alternation(ctx: Checking, summaries: dict[str, TrialSummary]) -> None:
    if ctx.protocol is None:
        return  # imported: no routine decided who was active first
    complete = sorted((s for s in summaries.values() if s.status == TrialStatus.COMPLETE), key=lambda s: s.number)
    for before, after in zip(complete, complete[1:], strict=False):
        if isinstance(before.first_active_agent, bool) or before.first_active_agent not in (1, 2):
            continue  # already reported on its own trial.json
        wanted = ctx.protocol.next_first_active_agent(before.first_active_agent)
        if after.first_active_agent != wanted:
            ctx.problem(
                ctx.root / trial_folder_name(after.number) / TRIAL_FILE,
                f"first_active_agent is {after.first_active_agent}, expected {wanted}: the first active "
                f"agent must alternate from the previous complete trial {trial_folder_name(before.number)}",
            )
