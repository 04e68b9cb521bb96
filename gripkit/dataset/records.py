"""The dataset's JSON records, typed: trial.json (`TrialRecord`), frames.json (`SubTrialRecord`), the journal's
header line (`SubTrialHeader`), an entry of dataset.json's trial index (`IndexEntry`) and a new dataset.json.

Each `to_json` is the one place its file's fields and their order are set; `from_json` reads back what the
writer wrote, unchanged (the round trip gives the same bytes) and raises KeyError/TypeError/ValueError on a
malformed file. Frames are `FrameRecord`s (`gripkit.dataset.frame_record`); labels and targets follow
`gripkit.dataset.labels`. Numbers are mm and seconds; a value never recorded is null.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from gripkit.clock import Clock
from gripkit.dataset import labels as _labels
from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.names import (
    FORMAT,
    RECORDED_AGENTS,
    VERSION,
    SubTrialStatus,
    TrialStatus,
    trial_folder_name,
    trial_number,
)
from gripkit.dataset.protocol import Protocol


def utc_now() -> str:
    """ISO 8601 UTC to the millisecond, "Z"-suffixed: the wall time dataset.json and trial.json record."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass(frozen=True)
class Timestamp:
    """When something happened: UTC wall time and the rig's monotonic clock (s)."""

    utc: str
    monotonic_s: float

    @classmethod
    def now(cls, clock: Clock) -> Timestamp:
        return cls(utc=utc_now(), monotonic_s=clock.now())

    def to_json(self) -> dict[str, Any]:
        return {"utc": self.utc, "monotonic_s": self.monotonic_s}

    @classmethod
    def from_json(cls, data: Any) -> Timestamp:
        return cls(utc=_text(data["utc"]), monotonic_s=_number(data["monotonic_s"]))


@dataclass(frozen=True)
class SubTrialEntry:
    """A sub-trial as trial.json lists it: index (1-based), folder name, active agent, status."""

    index: int
    folder: str
    active_agent: int
    status: SubTrialStatus

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "folder": self.folder, "active_agent": self.active_agent, "status": self.status}

    @classmethod
    def from_json(cls, data: Any) -> SubTrialEntry:
        return cls(index=_integer(data["index"]), folder=_text(data["folder"]),
                   active_agent=_integer(data["active_agent"]), status=SubTrialStatus(_text(data["status"])))


@dataclass(frozen=True)
class TrialRecord:
    """trial.json. Widths in mm: nominal (the preset's) and jittered (the ones the trial ran with). `ended` is
    None until the trial finishes (and stays None if the run was killed); status "in_progress" | "complete" |
    "interrupted" | "discarded" (a complete trial the operator rejected), `interruption` a one-line reason or
    None, `note` the operator's one line about the trial or None (absent from files written before it existed).
    An imported trial (`source`: what it was converted from) has no seed, widths or times: those are null."""

    trial: int
    name: str
    material: str
    sim_object: str | None
    seed: int | None
    nominal_initial_width_mm: float | None
    nominal_slip_opening_mm: float | None
    initial_width_mm: float | None
    slip_opening_mm: float | None
    first_active_agent: int
    started: Timestamp | None
    ended: Timestamp | None = None
    status: TrialStatus = TrialStatus.IN_PROGRESS
    interruption: str | None = None
    sub_trials: tuple[SubTrialEntry, ...] = ()
    reference_images: tuple[str, ...] = ()
    note: str | None = None
    source: dict[str, Any] | None = None

    @classmethod
    def begin(cls, number: int, *, started: Timestamp, **fields: Any) -> TrialRecord:
        """A trial just begun ("in_progress"), named by its number."""
        return cls(trial=number, name=trial_folder_name(number), started=started, **fields)

    def to_json(self) -> dict[str, Any]:
        nominal = (self.nominal_initial_width_mm, self.nominal_slip_opening_mm)
        data = {
            "trial": self.trial,
            "name": self.name,
            "material": self.material,
            "sim_object": self.sim_object,
            "seed": self.seed,
            "nominal": None if nominal == (None, None) else {"initial_width_mm": nominal[0],
                                                              "slip_opening_mm": nominal[1]},
            "initial_width_mm": self.initial_width_mm,
            "slip_opening_mm": self.slip_opening_mm,
            "first_active_agent": self.first_active_agent,
            "started": None if self.started is None else self.started.to_json(),
            "ended": None if self.ended is None else self.ended.to_json(),
            "status": self.status,
            "interruption": self.interruption,
            "sub_trials": [s.to_json() for s in self.sub_trials],
            "reference_images": list(self.reference_images),
            "note": self.note,
        }
        if self.source is not None:
            data["source"] = self.source
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrialRecord:
        nominal = data["nominal"] or {"initial_width_mm": None, "slip_opening_mm": None}
        source = data.get("source")
        if source is not None and not isinstance(source, dict):
            raise TypeError(f"source must be an object, got {type(source).__name__}")
        return cls(
            trial=_integer(data["trial"]),
            name=_text(data["name"]),
            material=_text(data["material"]),
            sim_object=_optional(_text, data["sim_object"]),
            seed=_optional(_integer, data["seed"]),
            nominal_initial_width_mm=_optional(_number, nominal["initial_width_mm"]),
            nominal_slip_opening_mm=_optional(_number, nominal["slip_opening_mm"]),
            initial_width_mm=_optional(_number, data["initial_width_mm"]),
            slip_opening_mm=_optional(_number, data["slip_opening_mm"]),
            first_active_agent=_integer(data["first_active_agent"]),
            started=_optional(Timestamp.from_json, data["started"]),
            ended=_optional(Timestamp.from_json, data["ended"]),
            status=TrialStatus(_text(data["status"])),
            interruption=_optional(_text, data["interruption"]),
            sub_trials=tuple(SubTrialEntry.from_json(s) for s in _list(data["sub_trials"])),
            reference_images=tuple(_text(n) for n in _list(data["reference_images"])),
            note=_optional(_text, data.get("note")),
            source=source,
        )


@dataclass(frozen=True)
class SubTrialHeader:
    """What is known when a sub-trial begins: its index, active agent and the opening it opens to (mm); the
    first line of its journal, and the head of its frames.json."""

    sub_trial: int
    active_agent: int
    slip_opening_mm: float | None

    @property
    def stationary_agent(self) -> int:
        return 3 - self.active_agent

    def to_json(self) -> dict[str, Any]:
        return {"sub_trial": self.sub_trial, "active_agent": self.active_agent,
                "stationary_agent": self.stationary_agent, "slip_opening_mm": self.slip_opening_mm}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SubTrialHeader:
        return cls(sub_trial=_integer(data["sub_trial"]), active_agent=_integer(data["active_agent"]),
                   slip_opening_mm=_optional(_number, data.get("slip_opening_mm")))


@dataclass(frozen=True)
class SubTrialRecord:
    """frames.json. A complete sub-trial carries its labels (S for every agent, or None for `empty`), its
    target rule and every frame's targets (mm); an interrupted one has none of them, and a reason. Format 3 also
    records the rule's margin, each agent's gripper count and how S was observed."""

    header: SubTrialHeader
    status: SubTrialStatus
    interruption: str | None
    frames: tuple[FrameRecord, ...]
    labels_mm: dict[str, float] | None = None
    target_rule: str | None = None
    empty_target_displacement_mm: float | None = None
    targets_mm: tuple[tuple[float, ...], ...] | None = None
    target_margin_counts: float | None = None
    mm_per_count: tuple[float | None, ...] | None = None
    slip_opening_source: str | None = None

    @classmethod
    def complete(
        cls,
        header: SubTrialHeader,
        frames: list[FrameRecord],
        material: str,
        slip_opening_mm: float | None,
        *,
        settings: _labels.TargetSettings,
        mm_per_count: tuple[float | None, ...],
        source: _labels.SlipSource | None,
    ) -> SubTrialRecord:
        """Labelled by the rule from S, the sub-trial's observed slippage opening (None for `empty`)."""
        rule = _labels.rule_fields(material, settings, mm_per_count)
        targets = _labels.frame_targets_mm(material, [r.measured_opening_mm for r in frames], slip_opening_mm,
                                           settings=settings, mm_per_count=mm_per_count)
        empty = material == _labels.EMPTY_MATERIAL
        return cls(
            header=header, status=SubTrialStatus.COMPLETE, interruption=None, frames=tuple(frames),
            labels_mm=_labels.sub_trial_labels_mm(material, slip_opening_mm, RECORDED_AGENTS),
            target_rule=rule["target_rule"],
            empty_target_displacement_mm=rule.get("empty_target_displacement_mm"),
            targets_mm=tuple(tuple(float(t) for t in row) for row in targets),
            target_margin_counts=None if empty else settings.margin_counts,
            mm_per_count=None if empty else mm_per_count,
            slip_opening_source=None if source is None or empty else source.value,
        )

    @classmethod
    def interrupted(cls, header: SubTrialHeader, frames: list[FrameRecord], reason: str | None) -> SubTrialRecord:
        """The pairs written before a stop; never labelled (its last opening is no slippage opening)."""
        return cls(header=header, status=SubTrialStatus.INTERRUPTED, interruption=reason, frames=tuple(frames))

    @property
    def target_settings(self) -> _labels.TargetSettings | None:
        """The format-3 rule the stored targets follow; None for older formats and `empty`."""
        if self.target_margin_counts is None or self.target_rule is None:
            return None
        return _labels.TargetSettings(_labels.TargetRule(self.target_rule), self.target_margin_counts)

    def to_json(self) -> dict[str, Any]:
        frames = [r.to_json() for r in self.frames]
        for frame, target in zip(frames, self.targets_mm or (), strict=False):
            frame["target_mm"] = list(target)
        data: dict[str, Any] = {
            **self.header.to_json(),
            "labels_mm": self.labels_mm,
            "status": self.status,
            "interruption": self.interruption,
            "frames": frames,
        }
        if self.target_rule is not None:
            data["target_rule"] = self.target_rule
        if self.empty_target_displacement_mm is not None:
            data["empty_target_displacement_mm"] = self.empty_target_displacement_mm
        if self.target_margin_counts is not None:
            data["target_margin_counts"] = self.target_margin_counts
        if self.mm_per_count is not None:
            data["mm_per_count"] = list(self.mm_per_count)
        if self.slip_opening_source is not None:
            data["slip_opening_source"] = self.slip_opening_source
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SubTrialRecord:
        raw_frames = _list(data["frames"])
        targets = [frame.get("target_mm") for frame in raw_frames]
        if any(t is not None for t in targets):
            targets_mm = tuple(tuple(_number(v) for v in _list(t)) for t in targets)
        else:
            targets_mm = None
        labels = data["labels_mm"]
        if labels is not None and not isinstance(labels, dict):
            raise TypeError(f"labels_mm must be an object or null, got {type(labels).__name__}")
        counts = data.get("mm_per_count")
        return cls(
            header=SubTrialHeader.from_json(data),
            status=SubTrialStatus(_text(data["status"])),
            interruption=_optional(_text, data["interruption"]),
            frames=tuple(FrameRecord.from_json(f) for f in raw_frames),
            labels_mm=labels,
            target_rule=_optional(_text, data.get("target_rule")),
            empty_target_displacement_mm=_optional(_number, data.get("empty_target_displacement_mm")),
            targets_mm=targets_mm,
            target_margin_counts=_optional(_number, data.get("target_margin_counts")),
            mm_per_count=None if counts is None else tuple(_optional(_number, c) for c in _list(counts)),
            slip_opening_source=_optional(_text, data.get("slip_opening_source")),
        )


@dataclass(frozen=True)
class IndexEntry:
    """A trial as dataset.json's index lists it: name, material, status, number of sub-trial folders."""

    name: str
    material: str
    status: TrialStatus
    sub_trials: int

    @classmethod
    def of(cls, trial: TrialRecord) -> IndexEntry:
        return cls(name=trial.name, material=trial.material, status=trial.status, sub_trials=len(trial.sub_trials))

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "material": self.material, "status": self.status, "sub_trials": self.sub_trials}


def with_index_entry(trials: list[Any], entry: IndexEntry) -> list[Any]:
    """dataset.json's trial index with `entry` added or replacing the trial's old entry, by trial number."""
    kept = [t for t in trials if t.get("name") != entry.name]
    kept.append(entry.to_json())
    kept.sort(key=lambda t: trial_number(str(t.get("name"))) or 0)
    return kept


def new_dataset_json(rig: dict[str, Any], protocol: Protocol, created_utc: str) -> dict[str, Any]:
    """dataset.json of a new dataset: format, version, the rig's description, the protocol, an empty index."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "created": created_utc,
        "rig": rig,
        "protocol": protocol.to_dict(),
        "protocol_sha256": protocol.sha256,
        "trials": [],
    }


def _integer(value: Any) -> int:
    if not isinstance(value, int):
        raise TypeError(f"expected an integer, got {value!r}")
    return value


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"expected a number, got {value!r}")
    return value


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise TypeError(f"expected a string, got {value!r}")
    return value


def _list(value: Any) -> list[Any]:
    if not isinstance(value, list):
        raise TypeError(f"expected a list, got {value!r}")
    return value


def _optional(parse: Any, value: Any) -> Any:
    return None if value is None else parse(value)
