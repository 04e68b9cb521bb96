"""Collection protocols and material presets: TOML files loaded into frozen dataclasses, checked key by key.

A protocol fixes the routine (sub-trials, pairs, jitter, speeds, settle times, the empty routine); a dataset
records it with its hash so a resume can refuse a different one. Every check names the file, the key and what
is allowed, and unknown keys are errors: a typo in a protocol must never silently fall back to a default.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field
from difflib import get_close_matches
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, UsageError
from ..safe_read import MIB, FileKind, load_toml, read_text

EMPTY_MATERIAL = "empty"
"""The material with nothing between the fingers: it runs the protocol's [empty] routine and never slips."""

_MATERIAL_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class Jitter:
    """Half-ranges (mm) of the uniform jitter drawn anew for every trial."""

    initial_width_mm: float
    slip_opening_mm: float


@dataclass(frozen=True)
class Motion:
    """Speeds, force, settle times and time-outs of the slippage routine."""

    grasp_speed_mm_s: float
    step_speed_mm_s: float
    return_speed_mm_s: float
    force_pct: float
    stationary_relax_mm: float
    pregrasp_margin_mm: float
    settle_after_grasp_s: float
    settle_after_step_s: float
    settle_between_sub_trials_s: float
    move_timeout_s: float
    frame_timeout_s: float


@dataclass(frozen=True)
class EmptyRoutine:
    """The `empty` material: both grippers close gradually from a start width toward contact or a floor."""

    start_width_mm: float
    closing_step_mm: float
    floor_width_mm: float
    stop_on_contact: bool


@dataclass(frozen=True)
class Supervision:
    """Frames on both sides of slip beyond the paper's opening steps (`gripkit.collect.labels.FramePhase`), so that
    training sees "too open: close" as well as "hold": light contact while the grasp closes in, and frames past
    the slippage opening."""

    light_contact_frames: int
    """Pairs recorded while both grippers close in count steps onto the object, from the first visible contact
    toward the initial width (sub-trial 1 of every trial); 0: none."""
    light_contact_from_mm: float
    """The count steps start this far wider than the nominal slippage opening (the object's width lies there)."""
    past_slip_counts: int
    """Frames at one, two, ... this many counts past the slippage opening, ending at the first frame whose sensor
    shows no contact; 0: none."""

    @classmethod
    def off(cls) -> Supervision:
        """The paper's routine: no frames beyond the opening steps (what a protocol without [supervision] runs)."""
        return cls(light_contact_frames=0, light_contact_from_mm=0.0, past_slip_counts=0)


@dataclass(frozen=True)
class Protocol:
    """One collection routine as loaded from its TOML file; `source` is where it came from (not hashed)."""

    name: str
    version: int
    description: str
    sub_trials: int
    pairs_per_sub_trial: int
    reference_frames: int
    first_active_agent: int
    alternate_first_active: bool
    jitter: Jitter
    motion: Motion
    empty: EmptyRoutine
    supervision: Supervision = field(default_factory=Supervision.off)
    source: str = field(default="", compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The protocol's content as the nested dict its TOML file holds (what dataset.json records)."""
        data = asdict(self)
        del data["source"]
        return data

    @property
    def sha256(self) -> str:
        """Hash of the canonical content (key order, comments and the file's path do not count)."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()

    @classmethod
    def from_dict(cls, data: Any, source: str) -> Protocol:
        """Check and build a protocol from its dict (a parsed TOML file or dataset.json's copy)."""
        return _protocol_from_dict(data, source)

    def next_first_active_agent(self, previous_first_active_agent: int | None) -> int:
        """The first active agent of the trial after a complete trial that started with the given agent."""
        if previous_first_active_agent is None or not self.alternate_first_active:
            return self.first_active_agent
        return 3 - previous_first_active_agent


def sub_trial_active_agent(first_active_agent: int, sub_trial: int) -> int:
    """Roles swap every sub-trial: odd sub-trials (1-based) have the trial's first active agent."""
    return first_active_agent if sub_trial % 2 == 1 else 3 - first_active_agent


@dataclass(frozen=True)
class MaterialPreset:
    """Nominal widths of one material (a lab overrides them with its own hand measurements)."""

    name: str
    description: str
    initial_width_mm: float
    slip_opening_mm: float
    sim_object: str | None = None
    provisional: bool = False
    grasp_check: bool = True
    """Confirm contact on both grippers before a trial records (`collect.grasp`); false only for a material
    nothing can confirm (no gOBJ stop, no visible imprint)."""
    source: str = field(default="", compare=False)


# ---- loading ---------------------------------------------------------------------------------------------


def load_protocol(path: Path | None = None) -> Protocol:
    """Load and check a protocol file; without a path, the built-in slippage routine."""
    source, data = _read_toml(path, "slippage.toml", "protocol")
    return _protocol_from_dict(data, source)


def load_materials(path: Path | None = None) -> dict[str, MaterialPreset]:
    """Load and check a presets file (it replaces the built-in one whole); without a path, the built-in."""
    source, data = _read_toml(path, "materials.toml", "materials")
    if not data:
        raise ConfigError(f"{source}: no materials defined (one [name] table per material)")
    presets: dict[str, MaterialPreset] = {}
    for name, table in data.items():
        if not _MATERIAL_NAME.match(name):
            raise ConfigError(
                f"{source}: material name {name!r} must be lower-case letters, digits and _ (starting with a letter)"
            )
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {name} must be a table [{name}], got {table!r}")
        values = _check_table(table, _MATERIAL_SPEC, source, f"{name}.")
        preset = MaterialPreset(name=name, source=source, **values)
        if name != EMPTY_MATERIAL and preset.slip_opening_mm <= preset.initial_width_mm:
            raise ConfigError(
                f"{source}: {name}.slip_opening_mm must be larger than {name}.initial_width_mm "
                f"({preset.initial_width_mm:g}), got {preset.slip_opening_mm:g}"
            )
        presets[name] = preset
    return presets


def get_material(name: str, materials: dict[str, MaterialPreset]) -> MaterialPreset:
    """The preset called `name`; an unknown name is a `UsageError` listing the valid ones."""
    if name in materials:
        return materials[name]
    valid = ", ".join(sorted(materials))
    near = get_close_matches(name, list(materials), n=1)
    hint = f"; did you mean {near[0]}?" if near else ""
    raise UsageError(f"unknown material {name!r} (valid: {valid}){hint}")


def draw_trial_widths(
    preset: MaterialPreset, protocol: Protocol, rng: np.random.Generator
) -> tuple[float, float]:
    """Draw one trial's (initial_width_mm, slip_opening_mm): the initial width nominal + U(-half, +half), the
    slippage opening nominal - U(0, half), only inward (the routine never opens past the measured opening to
    find it; the authors' code jittered it outward, past where the object falls).

    Refuses a preset whose slippage opening could be drawn at or below its initial width: the active gripper
    must always open from one to the other.
    """
    jitter = protocol.jitter
    gap = preset.slip_opening_mm - preset.initial_width_mm
    if preset.name != EMPTY_MATERIAL and gap <= jitter.initial_width_mm + jitter.slip_opening_mm:
        raise ConfigError(
            f"material {preset.name}: slip_opening_mm {preset.slip_opening_mm:g} must exceed initial_width_mm "
            f"{preset.initial_width_mm:g} by more than protocol {protocol.name}'s jitter "
            f"({jitter.initial_width_mm:g} + {jitter.slip_opening_mm:g} mm), or a trial could start at its "
            "slippage opening"
        )
    initial = preset.initial_width_mm + rng.uniform(-jitter.initial_width_mm, jitter.initial_width_mm)
    slip = preset.slip_opening_mm - rng.uniform(0.0, jitter.slip_opening_mm)
    return float(initial), float(slip)


# ---- checking --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Field:
    """What one key may hold: a kind ("number", "integer", "bool", "string") and an inclusive/open range."""

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    even: bool = False
    required: bool = True

    def describe(self) -> str:
        if self.kind == "bool":
            return "true or false"
        if self.kind == "string":
            return "a string"
        noun = ("an even integer" if self.even else "an integer") if self.kind == "integer" else "a number"
        if self.low is not None and self.high is not None:
            if self.low_open:
                return f"{noun} > {self.low:g} and <= {self.high:g}"
            if self.kind == "integer" and self.high - self.low == 1:
                return f"{self.low:g} or {self.high:g}"
            return f"{noun} in {self.low:g}..{self.high:g}"
        if self.low is not None:
            return f"{noun} {'>' if self.low_open else '>='} {self.low:g}"
        return noun

    def accepts(self, value: Any) -> bool:
        if self.kind == "bool":
            return isinstance(value, bool)
        if self.kind == "string":
            return isinstance(value, str) and value.strip() != ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.kind == "integer" and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and value > self.high:
            return False
        return not (self.even and value % 2)


def _number(low: float | None = None, high: float | None = None, *, low_open: bool = False) -> _Field:
    return _Field("number", low, high, low_open)


_SETTLE = _number(0, 60)
_SPEED = _number(0, 250, low_open=True)
"""No Robotiq 2F is faster (a 2F-140: 250 mm/s); the rig's limits then apply."""
_WIDTH = _number(0, 300, low_open=True)
"""No 2F opens wider (a 2F-140: 140 mm); the rig's limits then apply."""
_STEP = _number(0, 50, low_open=True)
_MOVE_TIMEOUT = _number(0, 600, low_open=True)
"""A motion may take up to ten minutes to be declared stuck: a larger time-out never fires."""
_FRAME_TIMEOUT = _number(0, 60, low_open=True)

_TOP_SPEC: dict[str, _Field] = {
    "name": _Field("string"),
    "version": _Field("integer", 1),
    "description": _Field("string"),
    "sub_trials": _Field("integer", 2, 20, even=True),
    "pairs_per_sub_trial": _Field("integer", 2, 100),  # frame indices stay two digits: names sort in order
    "reference_frames": _Field("integer", 1, 1000),
    "first_active_agent": _Field("integer", 1, 2),
    "alternate_first_active": _Field("bool"),
}

_SECTION_SPECS: dict[str, tuple[type, dict[str, _Field]]] = {
    "jitter": (Jitter, {"initial_width_mm": _number(0, 5), "slip_opening_mm": _number(0, 5)}),
    "motion": (
        Motion,
        {
            "grasp_speed_mm_s": _SPEED,
            "step_speed_mm_s": _SPEED,
            "return_speed_mm_s": _SPEED,
            "force_pct": _number(0, 100, low_open=True),
            "stationary_relax_mm": _number(0, 10),
            "pregrasp_margin_mm": _number(0, 100),
            "settle_after_grasp_s": _SETTLE,
            "settle_after_step_s": _SETTLE,
            "settle_between_sub_trials_s": _SETTLE,
            "move_timeout_s": _MOVE_TIMEOUT,
            "frame_timeout_s": _FRAME_TIMEOUT,
        },
    ),
    "supervision": (
        Supervision,
        {
            "light_contact_frames": _Field("integer", 0, 50),
            "light_contact_from_mm": _number(0, 20),
            "past_slip_counts": _Field("integer", 0, 10),
        },
    ),
    "empty": (
        EmptyRoutine,
        {
            "start_width_mm": _WIDTH,
            "closing_step_mm": _STEP,
            "floor_width_mm": _number(0, 300),
            "stop_on_contact": _Field("bool"),
        },
    ),
}

_OPTIONAL_SECTIONS = frozenset({"supervision"})

_MATERIAL_SPEC: dict[str, _Field] = {
    "description": _Field("string"),
    "initial_width_mm": _WIDTH,
    "slip_opening_mm": _WIDTH,
    "sim_object": _Field("string", required=False),
    "provisional": _Field("bool", required=False),
    "grasp_check": _Field("bool", required=False),
}


_TOML_FILES = {what: FileKind(f"a {what} file", MIB, ConfigError) for what in ("protocol", "materials")}
"""A protocol or presets file is a few kB; a MiB is more than any routine needs."""


def _read_toml(path: Path | None, builtin: str, what: str) -> tuple[str, dict[str, Any]]:
    """Parse a TOML file into (shown source name, data) by the bounded reader (`gripkit.safe_read`: a regular
    file, its size and depth capped); parse errors are one line with file and line."""
    kind = _TOML_FILES[what]
    if path is None:
        resource = resources.files("gripkit.protocols") / builtin
        source, text = str(resource), resource.read_text(encoding="utf-8")
    else:
        source = str(path)
        try:
            text = read_text(Path(path), kind)
        except FileNotFoundError:
            raise ConfigError(f"{source}: no such {what} file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{source}: cannot read the {what} file ({exc})") from None
    try:
        return source, load_toml(text, Path(source), kind)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {' '.join(str(exc).split())}") from None


def _check_table(table: dict[str, Any], spec: dict[str, _Field], source: str, prefix: str) -> dict[str, Any]:
    """Check every key of one table against its spec; numbers come back as floats."""
    unknown = sorted(set(table) - set(spec))
    if unknown:
        raise ConfigError(
            f"{source}: unknown key {prefix}{unknown[0]} (allowed in this table: {', '.join(spec)})"
        )
    values: dict[str, Any] = {}
    for key, rule in spec.items():
        if key not in table:
            if rule.required:
                raise ConfigError(f"{source}: missing key {prefix}{key} ({rule.describe()})")
            continue
        value = table[key]
        if not rule.accepts(value):
            raise ConfigError(f"{source}: {prefix}{key} must be {rule.describe()}, got {value!r}")
        values[key] = float(value) if rule.kind == "number" else value
    return values


def _protocol_from_dict(data: Any, source: str) -> Protocol:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a protocol must be a table of keys, got {type(data).__name__}")
    spec: dict[str, _Field | None] = {**_TOP_SPEC, **dict.fromkeys(_SECTION_SPECS)}
    unknown = sorted(set(data) - set(spec))
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]} (allowed: {', '.join(spec)})")
    top = _check_table({k: v for k, v in data.items() if k in _TOP_SPEC}, _TOP_SPEC, source, "")
    sections: dict[str, Any] = {}
    for name, (kind, section_spec) in _SECTION_SPECS.items():
        table = data.get(name)
        if table is None and name in _OPTIONAL_SECTIONS:
            continue  # a protocol written before the section existed runs without it (`Supervision.off`)
        if table is None:
            raise ConfigError(f"{source}: missing table [{name}]")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {name} must be a table [{name}], got {table!r}")
        sections[name] = kind(**_check_table(table, section_spec, source, f"{name}."))
    empty: EmptyRoutine = sections["empty"]
    if empty.floor_width_mm >= empty.start_width_mm:
        raise ConfigError(
            f"{source}: empty.floor_width_mm must be below empty.start_width_mm ({empty.start_width_mm:g}), "
            f"got {empty.floor_width_mm:g}"
        )
    return Protocol(**top, **sections, source=source)
