"""Collection protocols and material presets: TOML files loaded into frozen dataclasses, checked key by key.

A protocol fixes the routine (sub-trials, pairs, jitter, speeds, settle times, the empty routine); a dataset
records it with its hash so a resume can refuse a different one. Every check names the file, the key and what
is allowed, and unknown keys are errors: a typo in a protocol must never silently fall back to a default.
"""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import asdict, dataclass, field
from difflib import get_close_matches
from importlib import resources
from pathlib import Path
from typing import Any

from gripkit.dataset.widths import INITIAL_WIDTH, MAX_WIDTH_MM, SLIP_OPENING, width
from gripkit.errors import ConfigError, UsageError
from gripkit.files.safe_read import MIB, FileKind, load_toml, read_text
from gripkit.params import field_of, param, read_table

EMPTY_MATERIAL = "empty"
"""The material with nothing between the fingers: it runs the protocol's [empty] routine and never slips."""

_MATERIAL_NAME = re.compile(r"^[a-z][a-z0-9_]*$")

MAX_SPEED_MM_S = 250.0
"""No Robotiq 2F is faster (a 2F-140: 250 mm/s); the rig's limits then apply."""


def _speed(help: str) -> Any:  # noqa: A002
    return param(help=help, unit="mm/s", low=0, high=MAX_SPEED_MM_S, low_open=True)


def _settle(help: str) -> Any:  # noqa: A002
    return param(help=help, unit="s", low=0, high=60)


def _width(help: str) -> Any:  # noqa: A002
    return field_of(width("", help))


@dataclass(frozen=True)
class Jitter:
    """Half-ranges (mm) of the uniform jitter drawn anew for every trial."""

    initial_width_mm: float = param(help="Half-range of the initial width's jitter.", unit="mm", low=0, high=5)
    slip_opening_mm: float = param(help="Half-range of the slippage opening's jitter (inward).", unit="mm", low=0,
                                   high=5)


@dataclass(frozen=True)
class Motion:
    """Speeds, force, settle times and time-outs of the slippage routine."""

    grasp_speed_mm_s: float = _speed("Closing speed onto the object.")
    step_speed_mm_s: float = _speed("Speed of the active gripper's opening steps.")
    return_speed_mm_s: float = _speed("Speed back to the initial width between sub-trials.")
    force_pct: float = param(help="Grasp force.", unit="%", low=0, high=100, low_open=True)
    stationary_relax_mm: float = param(help="How far the stationary gripper relaxes.", unit="mm", low=0, high=10)
    pregrasp_margin_mm: float = param(help="Opening beyond the object before the grasp.", unit="mm", low=0,
                                      high=100)
    settle_after_grasp_s: float = _settle("Wait after the grasp.")
    settle_after_step_s: float = _settle("Wait after each opening step.")
    settle_between_sub_trials_s: float = _settle("Wait between sub-trials.")
    move_timeout_s: float = param(help="A motion not done by then is stuck (a larger time-out never fires).",
                                  unit="s", low=0, high=600, low_open=True)
    frame_timeout_s: float = param(help="A frame not read by then is a sensor failure.", unit="s", low=0, high=60,
                                   low_open=True)


@dataclass(frozen=True)
class EmptyRoutine:
    """The `empty` material: both grippers close gradually from a start width toward contact or a floor."""

    start_width_mm: float = _width("Both grippers start this wide.")
    closing_step_mm: float = param(help="Each closing step.", unit="mm", low=0, high=50, low_open=True)
    floor_width_mm: float = param(help="They close no further than this.", unit="mm", low=0, high=MAX_WIDTH_MM)
    stop_on_contact: bool = param(help="Stop closing at the first contact.")


@dataclass(frozen=True)
class Supervision:
    """Frames on both sides of slip beyond the paper's opening steps (`gripkit.dataset.labels.FramePhase`), so that
    training sees "too open: close" as well as "hold": light contact while the grasp closes in, and frames past
    the slippage opening."""

    light_contact_frames: int = param(help="Light-contact pairs of sub-trial 1.", low=0, high=50)
    """Pairs recorded while both grippers close in count steps onto the object, from the first visible contact
    toward the initial width (sub-trial 1 of every trial); 0: none."""
    light_contact_from_mm: float = param(help="Where the count steps start.", unit="mm", low=0, high=20)
    """The count steps start this far wider than the nominal slippage opening (the object's width lies there)."""
    past_slip_counts: int = param(help="Frames past the slippage opening.", unit="counts", low=0, high=10)
    """Frames at one, two, ... this many counts past the slippage opening, ending at the first frame whose sensor
    shows no contact; 0: none."""

    @classmethod
    def off(cls) -> Supervision:
        """The paper's routine: no frames beyond the opening steps (what a protocol without [supervision] runs)."""
        return cls(light_contact_frames=0, light_contact_from_mm=0.0, past_slip_counts=0)


@dataclass(frozen=True)
class Protocol:
    """One collection routine as loaded from its TOML file; `source` is where it came from (not hashed)."""

    name: str = param(help="The protocol's name.")
    version: int = param(help="Its version.", low=1)
    description: str = param(help="What it is for.")
    sub_trials: int = param(help="Sub-trials per trial (roles swap every one).", low=2, high=20, even=True)
    pairs_per_sub_trial: int = param(help="Frame pairs per sub-trial (two-digit indices sort in order).", low=2,
                                     high=100)
    reference_frames: int = param(help="No-contact reference frames per sensor.", low=1, high=1000)
    first_active_agent: int = param(help="The agent that opens first.", low=1, high=2)
    alternate_first_active: bool = param(help="Alternate the first active agent between trials.")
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
        import hashlib  # here: `collect --help` builds its width options from this module's specs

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
    description: str = param(help="What the material is.")
    initial_width_mm: float = field_of(INITIAL_WIDTH)
    slip_opening_mm: float = field_of(SLIP_OPENING)
    sim_object: str | None = param(None, "The catalog object the simulated rig grasps.", optional=True)
    provisional: bool = param(False, "Widths not yet measured on this rig.")
    grasp_check: bool = param(True, "Confirm contact before a trial records.")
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
        values = read_table(MaterialPreset, table, source, f"{name}.")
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


# ---- checking --------------------------------------------------------------------------------------------


_SECTIONS: dict[str, type] = {"jitter": Jitter, "motion": Motion, "supervision": Supervision, "empty": EmptyRoutine}
_OPTIONAL_SECTIONS = frozenset({"supervision"})


_TOML_FILES = {what: FileKind(f"a {what} file", MIB, ConfigError) for what in ("protocol", "materials")}
"""A protocol or presets file is a few kB; a MiB is more than any routine needs."""


def _read_toml(path: Path | None, builtin: str, what: str) -> tuple[str, dict[str, Any]]:
    """Parse a TOML file into (shown source name, data) by the bounded reader (`gripkit.files.safe_read`: a regular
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


def _protocol_from_dict(data: Any, source: str) -> Protocol:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a protocol must be a table of keys, got {type(data).__name__}")
    top = read_table(Protocol, {k: v for k, v in data.items() if k not in _SECTIONS}, source, "",
                     extra=tuple(_SECTIONS))
    sections: dict[str, Any] = {}
    for name, kind in _SECTIONS.items():
        table = data.get(name)
        if table is None and name in _OPTIONAL_SECTIONS:
            continue  # a protocol written before the section existed runs without it (`Supervision.off`)
        if table is None:
            raise ConfigError(f"{source}: missing table [{name}]")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {name} must be a table [{name}], got {table!r}")
        sections[name] = kind(**read_table(kind, table, source, f"{name}."))
    empty: EmptyRoutine = sections["empty"]
    if empty.floor_width_mm >= empty.start_width_mm:
        raise ConfigError(
            f"{source}: empty.floor_width_mm must be below empty.start_width_mm ({empty.start_width_mm:g}), "
            f"got {empty.floor_width_mm:g}"
        )
    return Protocol(**top, **sections, source=source)
