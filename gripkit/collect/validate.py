"""Checks a dataset folder against its layout contract (see `gripkit.collect.dataset`) and its protocol.

Every finding names the file or folder (relative to the dataset root) and what is wrong with it. Interrupted
data (a Ctrl-C, a fault, a full disk, a killed run's leftovers) is reported as a note, not a problem: a dataset
written by a killed collection validates clean.
"""

from __future__ import annotations

import math
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError, DataError
from .dataset import (
    COMPLETE_SUB,
    DATASET_FILE,
    FORMAT,
    FRAMES_FILE,
    INTERRUPTED_SUB,
    JOURNAL_FILE,
    LOCK_FILE,
    PARTIAL_SUB,
    PARTIAL_TRIAL,
    READABLE_VERSIONS,
    TRIAL_FILE,
    TRIAL_NAME,
    TRIAL_STATUSES,
    FrameRecord,
    complete_folder_name,
    read_journal,
    read_json_object,
    reference_file_name,
    trial_folder_name,
)
from .dataset.links import links_leaving
from .dataset.png_check import png_problem
from .grasp import GRASP_MIN_PX
from .labels import expected_slip
from .protocol import EMPTY_MATERIAL, Protocol, sub_trial_active_agent
from .validate_contact import contact_findings, unconfirmed_materials
from .validate_targets import SubTrialLabels, folder_slip_opening_mm, interrupted_label_problems, label_problems

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"
_JITTER_SLACK_MM = 1e-6


@dataclass(frozen=True)
class Problem:
    """One finding: where (relative to the dataset root) and what."""

    path: str
    what: str

    def __str__(self) -> str:
        return f"{self.path}: {self.what}"


@dataclass
class Report:
    """What `check_dataset` found: problems (the dataset is inconsistent) and notes (interrupted data)."""

    problems: list[Problem] = field(default_factory=list)
    notes: list[Problem] = field(default_factory=list)
    trials: int = 0
    sub_trials: int = 0
    pairs: int = 0
    images: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


def validate_dataset(root: Path) -> list[Problem]:
    """Every problem of the dataset at `root` (empty when it is consistent); missing root → `DataError`."""
    return check_dataset(root).problems


def check_dataset(root: Path) -> Report:
    """Problems and notes of the dataset at `root`; a missing folder or one without dataset.json is a `DataError`."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such dataset folder")
    if not (root / DATASET_FILE).is_file():
        raise DataError(f"{root}: not a gripkit dataset (no {DATASET_FILE})")
    return _Checker(root).run()


_Folder = tuple[int, str, int | None]
"""A checked sub-trial folder: index, "complete" | "interrupted" | "partial", active agent (None if unreadable)."""


@dataclass
class _TrialSummary:
    number: int
    status: str
    first_active_agent: Any


class _Checker:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.report = Report()
        self.protocol: Protocol | None = None
        self.images: list[Path] = []
        self.trial_meta: dict[str, dict[str, Any]] = {}
        self.version = 2
        self.agents = 2
        self.imported = False
        """An imported dataset ("source" in dataset.json) has no protocol, times, jitter or reference frames."""

    # ---- findings -------------------------------------------------------------------------------------

    def _rel(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix() if path != self.root else "."

    def problem(self, path: Path, what: str) -> None:
        self.report.problems.append(Problem(self._rel(path), what))

    def note(self, path: Path, what: str) -> None:
        self.report.notes.append(Problem(self._rel(path), what))

    def _load(self, path: Path, what: str) -> dict[str, Any] | None:
        try:
            return read_json_object(path, what)
        except DataError as exc:
            self.problem(path, str(exc).removeprefix(f"{path}: "))
            return None

    # ---- the dataset ----------------------------------------------------------------------------------

    def run(self) -> Report:
        for link, target in links_leaving(self.root):  # before anything is read through one
            self.problem(link, f"symbolic link to {target}, outside the dataset folder (not followed)")
        if self.report.problems:
            return self.report
        meta = self._check_dataset_json()
        if meta is not None:
            summaries = self._check_root_entries()
            self._check_index(meta, summaries)
            self._check_alternation(summaries)
            self._check_images()
            self._check_contact()
        return self.report

    def _check_contact(self) -> None:
        """Complete sub-trials that show no contact on a gripper (`validate_contact`)."""
        if self.imported:
            return
        unconfirmed = unconfirmed_materials()
        for name, meta in sorted(self.trial_meta.items()):
            for folder, agent, largest in contact_findings(self.root / name, meta):
                what = (f"no frame shows contact on agent {agent} (no gOBJ stop; at most {largest} px changed "
                        f"against the reference, {GRASP_MIN_PX} needed): was anything held?")
                if meta.get("material") in unconfirmed:
                    self.note(folder, what + f" ({meta.get('material')} cannot be confirmed)")
                else:
                    self.problem(folder, what)

    def _check_dataset_json(self) -> dict[str, Any] | None:
        path = self.root / DATASET_FILE
        meta = self._load(path, "a dataset description")
        if meta is None:
            return None
        if meta.get("format") != FORMAT:
            self.problem(path, f"format is {meta.get('format')!r}, expected {FORMAT!r}")
            return None
        version = meta.get("version")
        if isinstance(version, bool) or version not in READABLE_VERSIONS:
            readable = " and ".join(str(v) for v in READABLE_VERSIONS)
            self.problem(path, f"version is {version!r}, this gripkit reads versions {readable}")
            return None
        self.version = int(version)
        if not isinstance(meta.get("created"), str):
            self.problem(path, "created must be an ISO UTC time")
        rig = meta.get("rig")
        agents = rig.get("agents") if isinstance(rig, dict) else None
        self.imported = meta.get("source") is not None
        if self.imported:
            return self._check_imported(path, meta, agents)
        if not isinstance(agents, list) or len(agents) != 2:
            self.problem(path, "rig must describe two agents (Rig.describe())")
        try:
            self.protocol = Protocol.from_dict(meta.get("protocol"), "protocol")
        except ConfigError as exc:
            self.problem(path, f"unusable protocol: {exc}")
            return None
        if meta.get("protocol_sha256") != self.protocol.sha256:
            self.problem(path, "protocol_sha256 does not match the recorded protocol (edited by hand?)")
        if not isinstance(meta.get("trials"), list):
            self.problem(path, "trials must be a list")
            return None
        return meta

    def _check_imported(self, path: Path, meta: dict[str, Any], agents: Any) -> dict[str, Any] | None:
        """An imported dataset: no protocol to check against; one or two agents."""
        if not isinstance(meta.get("source"), str) or not meta["source"]:
            self.problem(path, f"source must name where the dataset was imported from, got {meta.get('source')!r}")
        if self.version < 2:
            self.problem(path, f"an imported dataset is format 2, got version {self.version}")
        if not isinstance(agents, list) or len(agents) not in (1, 2):
            self.problem(path, "rig must describe one or two agents")
            return None
        self.agents = len(agents)
        if not isinstance(meta.get("trials"), list):
            self.problem(path, "trials must be a list")
            return None
        return meta

    def _check_root_entries(self) -> dict[str, _TrialSummary]:
        summaries: dict[str, _TrialSummary] = {}
        for entry in sorted(self.root.iterdir()):
            name = entry.name
            if name in (DATASET_FILE, LOCK_FILE):
                continue
            if TRIAL_NAME.match(name) and entry.is_dir():
                summary = self._check_trial(entry)
                if summary is not None:
                    summaries[name] = summary
            elif PARTIAL_TRIAL.match(name) and entry.is_dir():
                self.note(entry, "a trial being created when the collection was killed (--resume finalises it)")
            elif name.startswith(".") and name.endswith(".tmp"):
                self.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
            else:
                self.problem(entry, "unexpected entry: not part of the dataset layout")
        return summaries

    def _check_index(self, meta: dict[str, Any], summaries: dict[str, _TrialSummary]) -> None:
        path = self.root / DATASET_FILE
        seen: set[str] = set()
        for position, entry in enumerate(meta["trials"]):
            if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
                self.problem(path, f"trials[{position}] must be an object with a name")
                continue
            name = entry["name"]
            if name in seen:
                self.problem(path, f"{name} is listed twice in the trial index")
            seen.add(name)
            trial_path = self.root / name
            if not TRIAL_NAME.match(name) or not trial_path.is_dir():
                self.problem(path, f"the trial index lists {name} but there is no folder {name}/")
                continue
            trial = self.trial_meta.get(name)
            if trial is None:
                continue
            expected = {
                "material": trial.get("material"),
                "status": trial.get("status"),
                "sub_trials": len(trial["sub_trials"]) if isinstance(trial.get("sub_trials"), list) else None,
            }
            for key, value in expected.items():
                if entry.get(key) != value:
                    self.problem(path, f"index entry {name}: {key} is {entry.get(key)!r}, {TRIAL_FILE} says {value!r}")
        for name in sorted(set(summaries) - seen):
            self.note(self.root / name, "not in the trial index yet: the collection was killed (--resume adds it)")

    def _check_alternation(self, summaries: dict[str, _TrialSummary]) -> None:
        if self.protocol is None:
            return  # imported: no routine decided who was active first
        complete = sorted((s for s in summaries.values() if s.status == "complete"), key=lambda s: s.number)
        for before, after in zip(complete, complete[1:], strict=False):
            if isinstance(before.first_active_agent, bool) or before.first_active_agent not in (1, 2):
                continue  # already reported on its own trial.json
            wanted = self.protocol.next_first_active_agent(before.first_active_agent)
            if after.first_active_agent != wanted:
                self.problem(
                    self.root / trial_folder_name(after.number) / TRIAL_FILE,
                    f"first_active_agent is {after.first_active_agent}, expected {wanted}: the first active "
                    f"agent must alternate from the previous complete trial {trial_folder_name(before.number)}",
                )

    # ---- one trial ------------------------------------------------------------------------------------

    def _check_trial(self, path: Path) -> _TrialSummary | None:
        self.report.trials += 1
        meta = self._load(path / TRIAL_FILE, "a trial description")
        if meta is None:
            self._check_trial_entries(path, None)  # its files are still checked, against what is known
            return None
        self.trial_meta[path.name] = meta
        json_path = path / TRIAL_FILE
        number = int(TRIAL_NAME.match(path.name).group(1))  # type: ignore[union-attr]
        status = meta.get("status")
        if meta.get("trial") != number or meta.get("name") != path.name:
            self.problem(
                json_path,
                f"trial {meta.get('trial')!r} / name {meta.get('name')!r} do not match the folder {path.name}",
            )
        if status not in TRIAL_STATUSES:
            self.problem(json_path, f"status must be one of {', '.join(TRIAL_STATUSES)}, got {status!r}")
        first = meta.get("first_active_agent")
        if isinstance(first, bool) or first not in self._agent_numbers():
            self.problem(json_path, f"first_active_agent must be {self._agent_choice()}, got {first!r}")
        if not isinstance(meta.get("material"), str):
            self.problem(json_path, "material must be a string")
        if not (meta.get("sim_object") is None or isinstance(meta.get("sim_object"), str)):
            self.problem(json_path, "sim_object must be a string or null")
        if not self.imported:  # an import has no seed, times or jitter: they were not recorded
            if not isinstance(meta.get("seed"), int) or isinstance(meta.get("seed"), bool):
                self.problem(json_path, f"seed must be an integer, got {meta.get('seed')!r}")
            self._check_times(json_path, meta)
            self._check_jitter(json_path, meta)
        if status == "in_progress":
            self.note(path, "still in progress: the collection was killed or is running (--resume finalises it)")
        elif status == "interrupted":
            self.note(path, f"interrupted: {meta.get('interruption') or 'no reason recorded'}")
        self._check_trial_entries(path, meta)
        return _TrialSummary(number, str(status), first)

    def _agent_numbers(self) -> tuple[int, ...]:
        return tuple(range(1, self.agents + 1))

    def _agent_choice(self) -> str:
        return " or ".join(str(a) for a in self._agent_numbers())

    def _check_times(self, json_path: Path, meta: dict[str, Any]) -> None:
        for key in ("started", "ended"):
            stamp = meta.get(key)
            if stamp is None and key == "ended" and meta.get("status") != "complete":
                continue
            whole = isinstance(stamp, dict) and isinstance(stamp.get("utc"), str)
            if not (whole and _finite(stamp.get("monotonic_s"))):
                self.problem(json_path, f"{key} must be {{utc, monotonic_s}}, got {stamp!r}")

    def _check_jitter(self, json_path: Path, meta: dict[str, Any]) -> None:
        assert self.protocol is not None
        nominal = meta.get("nominal")
        jitter = self.protocol.jitter
        for key, half_range in (("initial_width_mm", jitter.initial_width_mm),
                                ("slip_opening_mm", jitter.slip_opening_mm)):
            value = meta.get(key)
            centre = nominal.get(key) if isinstance(nominal, dict) else None
            if not (_finite(value) and _finite(centre)):
                self.problem(json_path, f"{key} and nominal.{key} must be numbers, got {value!r} and {centre!r}")
            elif abs(value - centre) > half_range + _JITTER_SLACK_MM:
                self.problem(
                    json_path,
                    f"{key} {value:g} is {abs(value - centre):.3f} mm from nominal {centre:g}, outside the "
                    f"protocol's jitter ±{half_range:g} mm",
                )

    def _check_trial_entries(self, path: Path, meta: dict[str, Any] | None) -> None:
        """The trial folder's entries; with `meta` None (a broken trial.json) only what needs no trial.json."""
        json_path = path / TRIAL_FILE
        status = "in_progress" if meta is None else meta.get("status")
        listed_refs = [] if meta is None else meta.get("reference_images")
        if not isinstance(listed_refs, list):
            self.problem(json_path, "reference_images must be a list")
            listed_refs = []
        refs_on_disk = {reference_file_name(a) for a in (1, 2) if (path / reference_file_name(a)).is_file()}
        listed_refs = [str(name) for name in listed_refs]
        for name in listed_refs:
            if name not in refs_on_disk:
                self.problem(path / str(name), f"listed in {TRIAL_FILE} but missing")
        wanted_refs = {reference_file_name(a) for a in self._agent_numbers()}
        if status == "complete" and not self.imported and set(listed_refs) != wanted_refs:
            self.problem(json_path, "a complete trial lists both reference_1.png and reference_2.png")
        for name in sorted(refs_on_disk):
            self.images.append(path / name)
            if status != "in_progress" and name not in listed_refs:
                self.problem(path / name, f"not listed in {TRIAL_FILE} reference_images")

        folders: dict[str, _Folder] = {}
        for entry in sorted(path.iterdir()):
            name = entry.name
            if name == TRIAL_FILE or name in refs_on_disk:
                continue
            if entry.is_dir() and (COMPLETE_SUB.match(name) or INTERRUPTED_SUB.match(name) or PARTIAL_SUB.match(name)):
                result = self._check_sub_trial(entry, meta or {})
                if result is not None:
                    folders[name] = result
            elif name.startswith(".") and name.endswith(".tmp"):
                self.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
            else:
                self.problem(entry, "unexpected entry: not part of the trial layout")
        if meta is not None:
            self._check_sub_trial_list(path, meta, folders)

    def _check_sub_trial_list(self, path: Path, meta: dict[str, Any], folders: dict[str, _Folder]) -> None:
        json_path = path / TRIAL_FILE
        status = meta.get("status")
        listed = meta.get("sub_trials")
        if not isinstance(listed, list):
            self.problem(json_path, "sub_trials must be a list")
            listed = []
        listed_names: set[str] = set()
        for entry in listed:
            if not isinstance(entry, dict):
                self.problem(json_path, f"sub_trials entry {entry!r} must be an object")
                continue
            name = str(entry.get("folder"))
            listed_names.add(name)
            found = folders.get(name)
            if found is None:
                if not (path / name).is_dir():
                    self.problem(json_path, f"lists sub-trial folder {name} but it is missing")
                continue
            index, sub_status, active = found
            sub_status = "interrupted" if sub_status == "partial" else sub_status
            known = (index, sub_status, entry.get("active_agent") if active is None else active)
            if (entry.get("index"), entry.get("status"), entry.get("active_agent")) != known:
                self.problem(
                    json_path,
                    f"sub_trials entry for {name} says index {entry.get('index')!r}, status "
                    f"{entry.get('status')!r}, active agent {entry.get('active_agent')!r}; the folder has "
                    f"{index}, {sub_status!r}, {active!r}",
                )
        if status != "in_progress":
            for name in sorted(set(folders) - listed_names):
                self.problem(path / name, f"not listed in {TRIAL_FILE} sub_trials")

        by_index = sorted(folders.values(), key=lambda f: f[0])
        indices = [f[0] for f in by_index]
        if indices != list(range(1, len(indices) + 1)):
            self.problem(path, f"sub-trial folders must be numbered 1, 2, ... in order, found {indices}")
        elif any(f[1] != "complete" for f in by_index[:-1]):
            self.problem(path, "only the last sub-trial of a trial may be interrupted")
        if status == "complete":
            done = sum(1 for f in by_index if f[1] == "complete")
            wanted_count = done if self.protocol is None else self.protocol.sub_trials  # an import: as many as it has
            if done != wanted_count or len(by_index) != done or not done:
                self.problem(
                    path,
                    f"a complete trial has {wanted_count or 'one or more'} complete sub-trials, found {done} "
                    f"complete of {len(by_index)}",
                )
        first = meta.get("first_active_agent")
        if first in self._agent_numbers() and not isinstance(first, bool):
            for name, (index, _, active) in folders.items():
                wanted = sub_trial_active_agent(first, index) if self.agents == 2 else first
                if active is not None and active != wanted:
                    self.problem(
                        path / name / FRAMES_FILE,
                        f"active_agent is {active!r}, expected {wanted}: roles swap every sub-trial starting "
                        f"from the trial's first_active_agent {first}",
                    )

    # ---- one sub-trial --------------------------------------------------------------------------------

    def _check_sub_trial(self, path: Path, trial: dict[str, Any]) -> _Folder | None:
        """Check one sub-trial folder; return (index, "complete"|"interrupted"|"partial", active agent or None
        where unreadable), or None for an empty folder a kill left."""
        name = path.name
        kind = "complete" if COMPLETE_SUB.match(name) else "interrupted" if INTERRUPTED_SUB.match(name) else "partial"
        match = COMPLETE_SUB.match(name) or INTERRUPTED_SUB.match(name) or PARTIAL_SUB.match(name)
        index = int(match.group(1))  # type: ignore[union-attr]
        self.report.sub_trials += 1
        frames_path = path / FRAMES_FILE
        has_frames_json = frames_path.is_file()
        has_journal = (path / JOURNAL_FILE).is_file()

        if kind == "complete" or has_frames_json:
            meta = self._load(frames_path, "a sub-trial description")
            if meta is None:
                return index, kind, None
            raw_frames = meta.get("frames")
        else:
            try:
                header, records = read_journal(path / JOURNAL_FILE)
            except DataError as exc:
                self.problem(path / JOURNAL_FILE, str(exc).removeprefix(f"{path / JOURNAL_FILE}: "))
                return index, kind, None
            if header is None:
                self.note(path, "empty sub-trial folder of a killed collection (--resume removes it)")
                return None
            meta = {**header, "status": "interrupted", "labels_mm": None}
            raw_frames = [r.to_json() for r in records]
        if kind == "complete" and has_journal:
            self.problem(path / JOURNAL_FILE, "a complete sub-trial keeps no journal")

        status = meta.get("status")
        if kind == "complete" and status != "complete":
            self.problem(frames_path, f"status is {status!r} in a folder named as complete")
        elif kind == "interrupted" and status != "interrupted":
            self.problem(frames_path, f"status is {status!r} in a folder named as interrupted")
        if kind == "partial":
            self.note(path, "sub-trial in flight when the collection was killed (--resume keeps it as interrupted)")
        elif kind == "interrupted":
            self.note(path, f"interrupted sub-trial: {meta.get('interruption') or 'no reason recorded'}")

        if meta.get("sub_trial") != index:
            self.problem(frames_path, f"sub_trial is {meta.get('sub_trial')!r}, the folder says {index}")
        active = meta.get("active_agent")
        if isinstance(active, bool) or active not in self._agent_numbers():
            self.problem(frames_path, f"active_agent must be {self._agent_choice()}, got {active!r}")
            return index, kind, None
        stationary = 3 - active if self.agents == 2 else None
        if meta.get("stationary_agent", stationary) != stationary:
            self.problem(frames_path, f"stationary_agent must be {stationary}, got {meta.get('stationary_agent')!r}")

        records = self._check_frames(path, raw_frames, trial, active, kind)
        if kind == "complete":
            self._check_labels(path, meta, raw_frames, records, trial, active, index)
        else:
            for what in interrupted_label_problems(meta, self.version):
                self.problem(frames_path, what)
        return index, kind, active

    def _check_labels(
        self, path: Path, meta: dict[str, Any], raw_frames: Any, records: list[FrameRecord], trial: dict[str, Any],
        active: int, index: int,
    ) -> None:
        if not isinstance(trial.get("material"), str):
            return  # trial.json is broken (reported on its own): which rule applies is unknown
        ctx = SubTrialLabels(
            version=self.version, material=str(trial.get("material")), active_agent=active, agents=self.agents,
            imported=self.imported, trial_slip_opening_mm=trial.get("slip_opening_mm"),
        )
        for what in label_problems(meta, raw_frames if isinstance(raw_frames, list) else [], records, ctx):
            self.problem(path / FRAMES_FILE, what)
        slip = folder_slip_opening_mm(meta, records, ctx)
        if slip is not None and path.name != complete_folder_name(index, slip):
            self.problem(
                path,
                f"folder name does not match the active agent's label {slip:.2f} mm "
                f"(expected {complete_folder_name(index, slip)})",
            )

    def _check_frames(
        self, path: Path, raw_frames: Any, trial: dict[str, Any], active: int, kind: str
    ) -> list[FrameRecord]:
        frames_path = path / FRAMES_FILE
        if not isinstance(raw_frames, list):
            self.problem(frames_path, "frames must be a list")
            return []
        records: list[FrameRecord] = []
        referenced: set[str] = {FRAMES_FILE, JOURNAL_FILE}
        material = str(trial.get("material"))
        slip_opening = trial.get("slip_opening_mm")
        for position, raw in enumerate(raw_frames):
            try:
                record = FrameRecord.from_json(raw)
            except (KeyError, TypeError, ValueError) as exc:
                self.problem(frames_path, f"frame {position} is malformed ({exc})")
                continue
            if record.agents != self.agents:
                self.problem(frames_path, f"frame {position} holds {record.agents} agent(s), the rig {self.agents}")
                continue
            if record.index != position:
                self.problem(frames_path, f"frame {position} has index {record.index}: indices run 0..count-1")
            files = raw.get("files")
            if files != list(record.files):
                self.problem(
                    frames_path,
                    f"frame {record.index}: files {files!r} do not match its sensors, measured openings and "
                    f"index (expected {list(record.files)})",
                )
            if not all(math.isfinite(v) for v in record.measured_opening_mm):
                self.problem(frames_path, f"frame {record.index}: measured_opening_mm must be finite")
            elif _finite(slip_opening) or material == EMPTY_MATERIAL:
                slip_opening = slip_opening if _finite(slip_opening) else math.inf  # empty: nothing ever slips
                for agent in self._agent_numbers():
                    wanted = expected_slip(material, agent, active, record.measured_opening_mm[agent - 1], slip_opening)
                    if record.slip[agent - 1] != wanted:
                        self.problem(
                            frames_path,
                            f"frame {record.index}: slip[{agent}] is {record.slip[agent - 1]}, expected {wanted} "
                            f"(opening {record.measured_opening_mm[agent - 1]:.2f} mm, slippage opening "
                            f"{slip_opening:.2f} mm, active agent {active})",
                        )
            self._check_clock(frames_path, record, records[-1] if records else None)
            for name in record.files:
                referenced.add(name)
                if (path / name).is_file():
                    self.images.append(path / name)
                else:
                    self.problem(path / name, f"missing (frame {record.index} of {FRAMES_FILE})")
            records.append(record)
        self.report.pairs += len(records)
        wanted_pairs = len(raw_frames) if self.protocol is None else self.protocol.pairs_per_sub_trial
        if kind == "complete" and len(raw_frames) != wanted_pairs:
            self.problem(frames_path, f"a complete sub-trial has {wanted_pairs} frames, found {len(raw_frames)}")
        for entry in sorted(path.iterdir()):
            if entry.name in referenced:
                continue
            if kind == "partial" and entry.suffix == ".png":
                self.note(entry, "image of the pair in flight when the collection was killed (not journalled)")
            elif entry.name.startswith(".") and entry.name.endswith(".tmp"):
                self.note(entry, "leftover of an interrupted atomic write (the real file is intact)")
            else:
                self.problem(entry, f"not referenced by {FRAMES_FILE}")
        return records

    def _check_clock(self, frames_path: Path, record: FrameRecord, before: FrameRecord | None) -> None:
        """Capture timestamps and counters never go backwards; a recording has them all (an import has none:
        its source did not record them, and they are never invented)."""
        for agent in self._agent_numbers():
            stamp, counter = record.sensor_timestamps_s[agent - 1], record.sensor_counters[agent - 1]
            if not self.imported and not (math.isfinite(stamp) and counter is not None):
                self.problem(frames_path, f"frame {record.index}: sensor {agent} timestamp or counter is missing")
            if before is None:
                continue
            if stamp < before.sensor_timestamps_s[agent - 1]:
                self.problem(frames_path, f"frame {record.index}: sensor {agent} timestamp goes backwards")
            previous = before.sensor_counters[agent - 1]
            if counter is not None and previous is not None and counter < previous:
                self.problem(frames_path, f"frame {record.index}: sensor {agent} counter goes backwards")

    # ---- images ---------------------------------------------------------------------------------------

    def _check_images(self) -> None:
        """Every referenced PNG is whole, decodes, and all have one size (decoded on two threads)."""
        with ThreadPoolExecutor(max_workers=2) as pool:
            shapes = list(pool.map(_image_shape, self.images))
        self.report.images = len(self.images)
        decoded = [(p, s) for p, s in zip(self.images, shapes, strict=True) if not isinstance(s, str)]
        for path, shape in zip(self.images, shapes, strict=True):
            if isinstance(shape, str):
                self.problem(path, shape)
        if not decoded:
            return
        common = Counter(s for _, s in decoded).most_common(1)[0][0]
        for path, shape in decoded:
            if shape != common:
                self.problem(path, f"image is {shape[1]}x{shape[0]}, the dataset's images are {common[1]}x{common[0]}")


def _image_shape(path: Path) -> tuple[int, ...] | str:
    """The decoded shape of a PNG, or what is wrong with it."""
    import cv2
    import numpy as np

    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"cannot read ({exc.strerror or exc})"
    if not data.startswith(_PNG_SIGNATURE):
        return "not a PNG file"
    if not data.endswith(_PNG_END):
        return "truncated PNG (no end chunk)"
    problem = png_problem(data)  # before decoding: bounded memory, and libpng stays silent
    if problem is not None:
        return problem
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        return "PNG does not decode (corrupt)"
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        return f"not an 8-bit RGB image (shape {image.shape}, {image.dtype})"
    return tuple(image.shape)


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
