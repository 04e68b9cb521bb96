"""Reading a dataset folder back: `open_dataset` → `Dataset` → `Trial` → `SubTrial`, for every readable format
version, with labels and targets by the rule (`gripkit.dataset.labels`). Folders are the truth: a trial the
index lacks, a `.partial` sub-trial and an in-progress trial that a kill left are read as interrupted data.
The metadata is shown as stored (`meta`), so that a reader of a hand-edited file sees what is there."""

from __future__ import annotations

from difflib import get_close_matches
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset import labels as _labels
from gripkit.dataset.folders import sub_trial_folders, trial_numbers_on_disk
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import read_json, read_json_object
from gripkit.dataset.journal import read_journal
from gripkit.dataset.names import (
    DATASET_FILE,
    FORMAT,
    FRAMES_FILE,
    JOURNAL_FILE,
    PARTIAL_SUB,
    READABLE_VERSIONS,
    RECORDED_AGENTS,
    TRIAL_FILE,
    SubTrialStatus,
    TrialStatus,
    reference_file_name,
    sub_trial_index,
    trial_folder_name,
    trial_number,
)
from gripkit.dataset.png import load_png
from gripkit.dataset.protocol import EMPTY_MATERIAL, Protocol
from gripkit.dataset.rigcheck import agent_count, identity, mm_per_count, table_or_empty
from gripkit.errors import DataError, GripkitError


class SubTrial:
    """One sub-trial folder as read back: its frames.json (or the journal of one a kill left behind)."""

    def __init__(
        self, trial: Trial, path: Path, recorded: tuple[dict[str, Any], list[FrameRecord]] | None = None
    ) -> None:
        self.trial = trial
        self.path = path
        self.folder = path.name
        self.partial = bool(PARTIAL_SUB.match(path.name))
        if recorded is not None:  # a pack's copy of frames.json (`gripkit.dataset.packed`)
            meta, self.frames = recorded
        elif (path / FRAMES_FILE).exists():
            meta = read_json_object(path / FRAMES_FILE, "a sub-trial description")
            try:
                self.frames = [FrameRecord.from_json(f) for f in meta["frames"]]
            except (KeyError, TypeError, ValueError) as exc:
                raise DataError(f"{path / FRAMES_FILE}: malformed frames ({exc})") from None
        else:
            header, self.frames = read_journal(path / JOURNAL_FILE)
            meta = {**(header or {}), "status": SubTrialStatus.INTERRUPTED.value, "labels_mm": None}
        if self.partial:
            meta["status"] = SubTrialStatus.INTERRUPTED.value
        self.meta: dict[str, Any] = meta
        self.status = str(meta.get("status"))
        self.active_agent = meta.get("active_agent")
        recorded = agent_count(trial.dataset.meta.get("rig")) or RECORDED_AGENTS
        self.agents = self.frames[0].agents if self.frames else recorded
        labels = meta.get("labels_mm")
        try:
            self.index = int(meta.get("sub_trial") or sub_trial_index(path.name) or 0)
            if labels is not None:  # either format: a number per agent (format 2: all equal to S)
                [float(labels[str(agent)]) for agent in range(1, self.agents + 1)]
            slip = None
            if self.status == SubTrialStatus.COMPLETE and trial.material != EMPTY_MATERIAL:
                slip = _labels.stored_slip_opening_mm(labels, self.active_agent)
        except (KeyError, TypeError, ValueError) as exc:
            where = path / FRAMES_FILE if (path / FRAMES_FILE).exists() else path / JOURNAL_FILE
            raise DataError(f"{where}: malformed sub_trial or labels_mm ({type(exc).__name__}: {exc})") from None
        self.measured_slip_opening_mm: float | None = slip
        """S: the sub-trial's observed slippage opening (None: interrupted, or `empty`)."""
        self.labels_mm: tuple[float, ...] | None = None if slip is None else (slip,) * self.agents
        """Every agent's label, by the rule (a format-1 stationary label is replaced by S)."""
        self._targets: np.ndarray | None = None

    @property
    def phases(self) -> list[_labels.FramePhase]:
        """What the routine did at each frame (formats 1 and 2: every frame an opening step)."""
        return [r.opening_phase for r in self.frames]

    @property
    def mm_per_count(self) -> tuple[float | None, ...]:
        """Each agent's gripper count (mm): as frames.json records it (format 3), else from the rig."""
        stored = self.meta.get("mm_per_count")
        if isinstance(stored, list) and len(stored) == self.agents:
            return tuple(float(c) if isinstance(c, int | float) and not isinstance(c, bool) else None
                         for c in stored)
        if self.trial.dataset.source is not None:  # an import: its gripper's counts are unknown
            return (None,) * self.agents
        return mm_per_count(self.trial.dataset.meta.get("rig"), self.agents)

    @property
    def target_settings(self) -> _labels.TargetSettings:
        """The rule the stored targets follow (format 3), else the default rule an older format is relabelled by."""
        rule, margin = self.meta.get("target_rule"), self.meta.get("target_margin_counts")
        if rule in {r.value for r in _labels.TargetRule} and isinstance(margin, int | float):
            try:
                return _labels.TargetSettings(_labels.TargetRule(rule), float(margin))
            except GripkitError:
                pass
        return _labels.TargetSettings()

    @property
    def targets_mm(self) -> np.ndarray | None:
        """(frames, agents) float64: the terminal target of each frame for each agent in mm, by the rule the
        sub-trial records (format 3) or the default rule (older formats, relabelled); None for an interrupted or
        in-flight sub-trial."""
        if self._targets is None:
            self._targets = self.targets_for(self.target_settings)
        return None if self._targets is None else self._targets.copy()

    def targets_for(self, settings: _labels.TargetSettings) -> np.ndarray | None:
        """The targets by another rule than the recorded one (training asks for its own)."""
        openings = [r.measured_opening_mm for r in self.frames]
        return _labels.sub_trial_targets_mm(
            self.trial.material, self.status == SubTrialStatus.COMPLETE, openings, self.measured_slip_opening_mm,
            settings=settings, mm_per_count=self.mm_per_count,
        )

    def load_images(self, index: int) -> tuple[np.ndarray, ...]:
        """The RGB images of frame `index`, one per agent (sensor 1, sensor 2; one image for a one-sensor set)."""
        for record in self.frames:
            if record.index == index:
                return tuple(load_png(self.path / name) for name in record.files)
        raise DataError(f"{self.path}: no frame {index} (frames 0..{len(self.frames) - 1})")


class Trial:
    """One trial folder as read back."""

    def __init__(self, dataset: Dataset, path: Path, meta: dict[str, Any] | None = None) -> None:
        self.dataset = dataset
        self.path = path
        self.name = path.name
        self.number = trial_number(path.name) or 0
        meta = read_json_object(path / TRIAL_FILE, "a trial description") if meta is None else meta
        self.meta: dict[str, Any] = meta
        self.material = str(meta.get("material"))
        self.status = str(meta.get("status"))

    def sub_trials(self) -> list[SubTrial]:
        """Complete, interrupted and in-flight sub-trials, by index."""
        return [SubTrial(self, folder) for folder in sub_trial_folders(self.path, partial=True)]

    def load_reference(self, agent: int) -> np.ndarray:
        """The no-contact reference frame of sensor `agent` for this trial, RGB."""
        return load_png(self.path / reference_file_name(agent))


class Dataset:
    """A dataset folder as read back: dataset.json and the trial folders on disk."""

    def __init__(self, root: Path, meta: dict[str, Any]) -> None:
        self.root = root
        self.meta = meta

    @property
    def protocol(self) -> Protocol:
        if self.source is not None:
            raise DataError(f"{self.root}: an imported dataset ({self.source}) was not recorded with a protocol")
        return Protocol.from_dict(self.meta.get("protocol"), str(self.root / DATASET_FILE))

    @property
    def version(self) -> int:
        return int(self.meta["version"])

    @property
    def source(self) -> str | None:
        """Where an imported dataset came from ("letac-mpc import"); None for one gripkit recorded."""
        source = self.meta.get("source")
        return None if source is None else str(source)

    @property
    def agents(self) -> int:
        """How many agents (gripper and sensor) each frame holds: 2 on this rig, 1 for a one-sensor import."""
        count = agent_count(self.meta.get("rig"))
        if count is None:
            raise DataError(f"{self.root / DATASET_FILE}: the rig must describe one or two agents")
        return count

    def trial_names(self) -> list[str]:
        numbers = sorted(n for n in trial_numbers_on_disk(self.root) if (self.root / trial_folder_name(n)).is_dir())
        return [trial_folder_name(n) for n in numbers]

    def trials(self) -> list[Trial]:
        """Every trial folder, by number (folders are the truth: the index may lag behind after a kill)."""
        return [self._trial_named(name) for name in self.trial_names()]

    def kept_trials(self) -> list[Trial]:
        """The trials data is learned from or handed on: every one but those the operator discarded."""
        return [trial for trial in self.trials() if trial.status != TrialStatus.DISCARDED]

    def _trial_named(self, name: str) -> Trial:
        return Trial(self, self.root / name)

    def trial(self, name: str | int) -> Trial:
        """A trial by "trial_012", "012", "12" or 12; an unknown one is a `DataError` naming near matches."""
        text = str(name).strip()
        digits = text.removeprefix("trial_")
        wanted = trial_folder_name(int(digits)) if digits.isdigit() else text
        names = self.trial_names()
        if wanted in names:
            return self._trial_named(wanted)
        near = get_close_matches(wanted, names, n=3, cutoff=0.6)
        hint = f"; near: {', '.join(near)}" if near else ""
        span = f"{names[0]}..{names[-1]}" if names else "none"
        raise DataError(f"{self.root}: no trial {text!r} (trials: {span}){hint}")

    def info(self) -> dict[str, Any]:
        """Counts for a summary: trials per material and status, sub-trials and pairs per status, bytes."""
        materials: dict[str, dict[str, int]] = {}
        sub_trials = {s.value: 0 for s in SubTrialStatus}
        pairs = {s.value: 0 for s in SubTrialStatus}
        for trial in self.trials():
            counts = materials.setdefault(trial.material, {s.value: 0 for s in TrialStatus})
            counts[trial.status] = counts.get(trial.status, 0) + 1
            for sub in trial.sub_trials():
                kind = SubTrialStatus.COMPLETE if sub.status == SubTrialStatus.COMPLETE else SubTrialStatus.INTERRUPTED
                sub_trials[kind] += 1
                pairs[kind] += len(sub.frames)
        size = self.root.stat().st_size if self.root.is_file() else sum(
            p.stat().st_size for p in self.root.rglob("*") if p.is_file())
        protocol = table_or_empty(self.meta.get("protocol"))
        rig = table_or_empty(self.meta.get("rig"))
        agents = rig.get("agents") if isinstance(rig.get("agents"), list) else []
        return {
            "root": str(self.root),
            "format": self.meta.get("format"),
            "version": self.meta.get("version"),
            "labels": labels_note(self.meta.get("version")),
            "source": self.source,
            "created": self.meta.get("created"),
            "protocol": {"name": protocol.get("name"), "version": protocol.get("version"),
                         "sha256": self.meta.get("protocol_sha256")},
            "simulated": bool(rig.get("simulated")),
            "agents": [{"agent": i, **identity(a)} for i, a in enumerate(agents, start=1)],
            "trials": sum(sum(c.values()) for c in materials.values()),
            "materials": materials,
            "sub_trials": sub_trials,
            "pairs": pairs,
            "bytes": size,
        }


LABELS_NOTE_SETTINGS = ("the target rule paper",)
"""What `labels_note` names, for `dataset info` to add the command line's words to."""


def labels_note(version: Any) -> str:
    """How the labels a reader returns relate to the files, for `dataset info`; it names `LABELS_NOTE_SETTINGS`."""
    default = _labels.TargetSettings()
    rule = (
        "every agent's target is the sub-trial's observed slippage opening S minus a margin of gripper counts "
        f"(default {default.margin_counts:g}; training with the target rule paper trains on S itself); empty: each "
        f"frame's opening {_labels.EMPTY_TARGET_DISPLACEMENT_MM:+g} mm"
    )
    if version == 1:
        return f"format 1, relabelled on load (the files give the stationary gripper its own opening): {rule}"
    if version == 2:
        return f"format 2, relabelled on load (the files hold S as the target): {rule}"
    return f"as stored: {rule}"


def read_dataset_meta(root: Path) -> dict[str, Any]:
    """dataset.json of `root`, checked to be a gripkit dataset of a readable version with a trial index."""
    path = root / DATASET_FILE
    if not path.exists():
        raise DataError(f"{root}: not a gripkit dataset (no {DATASET_FILE})")
    return read_dataset_meta_dict(read_json(path), str(path))


def read_dataset_meta_dict(meta: Any, path: str) -> dict[str, Any]:
    """dataset.json's content (from its file, or a pack's copy), checked as `read_dataset_meta` does."""
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise DataError(f"{path}: not a gripkit dataset (format {found!r}, expected {FORMAT!r})")
    if isinstance(meta.get("version"), bool) or meta.get("version") not in READABLE_VERSIONS:
        readable = ", ".join(str(v) for v in READABLE_VERSIONS[:-1]) + f" and {READABLE_VERSIONS[-1]}"
        raise DataError(f"{path}: dataset format version {meta.get('version')!r}, this gripkit reads {readable}")
    if not isinstance(meta.get("trials"), list):
        raise DataError(f"{path}: trials must be a list")
    return meta
