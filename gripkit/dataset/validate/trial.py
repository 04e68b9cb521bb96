"""One trial folder against its trial.json: identity, status, seed, times, jitter within the protocol's, reference
frames, the sub-trial list and the roles' alternation from sub-trial to sub-trial."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gripkit.dataset import (
    COMPLETE_SUB,
    FRAMES_FILE,
    INTERRUPTED_SUB,
    PARTIAL_SUB,
    TRIAL_FILE,
    TRIAL_NAME,
    TRIAL_STATUSES,
    SubTrialKind,
    SubTrialStatus,
    TrialStatus,
    reference_file_name,
)
from gripkit.dataset.protocol import sub_trial_active_agent
from gripkit.dataset.validate.state import Checking, Folder, finite_number
from gripkit.dataset.validate.sub_trial import check_sub_trial
from gripkit.files.atomic import is_temporary

_JITTER_SLACK_MM = 1e-6


@dataclass


class TrialSummary:
    """What the dataset-wide checks need of a trial: its number, status and first active agent."""

    number: int
    status: str
    first_active_agent: Any


def check_trial(ctx: Checking, path: Path) -> TrialSummary | None:
    ctx.report.trials += 1
    meta = ctx.load(path / TRIAL_FILE, "a trial description")
    if meta is None:
        _check_trial_entries(ctx, path, None)  # its files are still checked, against what is known
        return None
    ctx.trial_meta[path.name] = meta
    json_path = path / TRIAL_FILE
    number = int(TRIAL_NAME.match(path.name).group(1))  # type: ignore[union-attr]
    status = meta.get("status")
    if meta.get("trial") != number or meta.get("name") != path.name:
        ctx.problem(
            json_path,
            f"trial {meta.get('trial')!r} / name {meta.get('name')!r} do not match the folder {path.name}",
        )
    if status not in TRIAL_STATUSES:
        ctx.problem(json_path, f"status must be one of {', '.join(TRIAL_STATUSES)}, got {status!r}")
    first = meta.get("first_active_agent")
    if isinstance(first, bool) or first not in ctx.agent_numbers():
        ctx.problem(json_path, f"first_active_agent must be {ctx.agent_choice()}, got {first!r}")
    if not isinstance(meta.get("material"), str):
        ctx.problem(json_path, "material must be a string")
    if not (meta.get("sim_object") is None or isinstance(meta.get("sim_object"), str)):
        ctx.problem(json_path, "sim_object must be a string or null")
    if not ctx.imported:  # an import has no seed, times or jitter: they were not recorded
        if not isinstance(meta.get("seed"), int) or isinstance(meta.get("seed"), bool):
            ctx.problem(json_path, f"seed must be an integer, got {meta.get('seed')!r}")
        _check_times(ctx, json_path, meta)
        _check_jitter(ctx, json_path, meta)
    if status == TrialStatus.IN_PROGRESS:
        ctx.note(path, "still in progress: the collection was killed or is running; resuming finalises it",
                 settings=("resuming",))
    elif status == TrialStatus.INTERRUPTED:
        ctx.note(path, f"interrupted: {meta.get('interruption') or 'no reason recorded'}")
    _check_trial_entries(ctx, path, meta)
    return TrialSummary(number, str(status), first)


def _check_times(ctx: Checking, json_path: Path, meta: dict[str, Any]) -> None:
    for key in ("started", "ended"):
        stamp = meta.get(key)
        if stamp is None and key == "ended" and meta.get("status") != TrialStatus.COMPLETE:
            continue
        whole = isinstance(stamp, dict) and isinstance(stamp.get("utc"), str)
        if not (whole and finite_number(stamp.get("monotonic_s"))):
            ctx.problem(json_path, f"{key} must be {{utc, monotonic_s}}, got {stamp!r}")


def _check_jitter(ctx: Checking, json_path: Path, meta: dict[str, Any]) -> None:
    assert ctx.protocol is not None
    nominal = meta.get("nominal")
    jitter = ctx.protocol.jitter
    for key, half_range in (("initial_width_mm", jitter.initial_width_mm),
                            ("slip_opening_mm", jitter.slip_opening_mm)):
        value = meta.get(key)
        centre = nominal.get(key) if isinstance(nominal, dict) else None
        if not (finite_number(value) and finite_number(centre)):
            ctx.problem(json_path, f"{key} and nominal.{key} must be numbers, got {value!r} and {centre!r}")
        elif abs(value - centre) > half_range + _JITTER_SLACK_MM:
            ctx.problem(
                json_path,
                f"{key} {value:g} is {abs(value - centre):.3f} mm from nominal {centre:g}, outside the "
                f"protocol's jitter ±{half_range:g} mm",
            )


def _check_trial_entries(ctx: Checking, path: Path, meta: dict[str, Any] | None) -> None:
    """The trial folder's entries; with `meta` None (a broken trial.json) only what needs no trial.json."""
    json_path = path / TRIAL_FILE
    status = TrialStatus.IN_PROGRESS if meta is None else meta.get("status")
    listed_refs = [] if meta is None else meta.get("reference_images")
    if not isinstance(listed_refs, list):
        ctx.problem(json_path, "reference_images must be a list")
        listed_refs = []
    refs_on_disk = {reference_file_name(a) for a in (1, 2) if (path / reference_file_name(a)).is_file()}
    listed_refs = [str(name) for name in listed_refs]
    for name in listed_refs:
        if name not in refs_on_disk:
            ctx.problem(path / str(name), f"listed in {TRIAL_FILE} but missing")
    wanted_refs = {reference_file_name(a) for a in ctx.agent_numbers()}
    if status == TrialStatus.COMPLETE and not ctx.imported and set(listed_refs) != wanted_refs:
        ctx.problem(json_path, "a complete trial lists both reference_1.png and reference_2.png")
    for name in sorted(refs_on_disk):
        ctx.images.append(path / name)
        if status != TrialStatus.IN_PROGRESS and name not in listed_refs:
            ctx.problem(path / name, f"not listed in {TRIAL_FILE} reference_images")

    folders: dict[str, Folder] = {}
    for entry in sorted(path.iterdir()):
        name = entry.name
        if name == TRIAL_FILE or name in refs_on_disk:
            continue
        if entry.is_dir() and (COMPLETE_SUB.match(name) or INTERRUPTED_SUB.match(name) or PARTIAL_SUB.match(name)):
            result = check_sub_trial(ctx, entry, meta or {})
            if result is not None:
                folders[name] = result
        elif is_temporary(name):
            ctx.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
        else:
            ctx.problem(entry, "unexpected entry: not part of the trial layout")
    if meta is not None:
        _check_sub_trial_list(ctx, path, meta, folders)


def _check_sub_trial_list(ctx: Checking, path: Path, meta: dict[str, Any], folders: dict[str, Folder]) -> None:
    json_path = path / TRIAL_FILE
    status = meta.get("status")
    listed = meta.get("sub_trials")
    if not isinstance(listed, list):
        ctx.problem(json_path, "sub_trials must be a list")
        listed = []
    listed_names: set[str] = set()
    for entry in listed:
        if not isinstance(entry, dict):
            ctx.problem(json_path, f"sub_trials entry {entry!r} must be an object")
            continue
        name = str(entry.get("folder"))
        listed_names.add(name)
        found = folders.get(name)
        if found is None:
            if not (path / name).is_dir():
                ctx.problem(json_path, f"lists sub-trial folder {name} but it is missing")
            continue
        index, sub_status, active = found
        sub_status = str(SubTrialStatus.INTERRUPTED if sub_status == SubTrialKind.PARTIAL else sub_status)
        known = (index, sub_status, entry.get("active_agent") if active is None else active)
        if (entry.get("index"), entry.get("status"), entry.get("active_agent")) != known:
            ctx.problem(
                json_path,
                f"sub_trials entry for {name} says index {entry.get('index')!r}, status "
                f"{entry.get('status')!r}, active agent {entry.get('active_agent')!r}; the folder has "
                f"{index}, {sub_status!r}, {active!r}",
            )
    if status != TrialStatus.IN_PROGRESS:
        for name in sorted(set(folders) - listed_names):
            ctx.problem(path / name, f"not listed in {TRIAL_FILE} sub_trials")

    by_index = sorted(folders.values(), key=lambda f: f[0])
    indices = [f[0] for f in by_index]
    if indices != list(range(1, len(indices) + 1)):
        ctx.problem(path, f"sub-trial folders must be numbered 1, 2, ... in order, found {indices}")
    elif any(f[1] != SubTrialKind.COMPLETE for f in by_index[:-1]):
        ctx.problem(path, "only the last sub-trial of a trial may be interrupted")
    if status == TrialStatus.COMPLETE:
        done = sum(1 for f in by_index if f[1] == SubTrialKind.COMPLETE)
        wanted_count = done if ctx.protocol is None else ctx.protocol.sub_trials  # an import: as many as it has
        if done != wanted_count or len(by_index) != done or not done:
            ctx.problem(
                path,
                f"a complete trial has {wanted_count or 'one or more'} complete sub-trials, found {done} "
                f"complete of {len(by_index)}",
            )
    first = meta.get("first_active_agent")
    if first in ctx.agent_numbers() and not isinstance(first, bool):
        for name, (index, _, active) in folders.items():
            wanted = sub_trial_active_agent(first, index) if ctx.agents == 2 else first
            if active is not None and active != wanted:
                ctx.problem(
                    path / name / FRAMES_FILE,
                    f"active_agent is {active!r}, expected {wanted}: roles swap every sub-trial starting "
                    f"from the trial's first_active_agent {first}",
                )
