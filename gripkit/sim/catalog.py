"""The object catalog: what the simulated grippers can hold, and the GelSight Mini gel they press with.

The catalog is a TOML file (`objects.toml` beside this module by default) so a lab can add its own objects
without touching code; every entry is checked on load and a bad one is named by file, entry and key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from functools import cache
from pathlib import Path
from typing import Any

from gripkit.errors import ConfigError, UsageError
from gripkit.files.safe_read import FileKind, read_toml
from gripkit.params import Param, param, read_table, unknown_key

DEFAULT_CATALOG = Path(__file__).with_name("objects.toml")
MAX_CATALOG_BYTES = 1_000_000
"""A catalog is a few kB; a larger file is not one (and is not read: `gripkit.files.safe_read`)."""
SHAPES = ("block", "cylinder", "bag", "none")
"""Contact shapes the world and the renderer know; "none" is the empty catalog entry (nothing to touch)."""
TEXTURES = ("smooth", "grain", "print", "peel", "cells")
"""Surface textures the renderer presses into the gel (`gripkit.sim.texture`)."""
VARIED_KEYS = ("mass_kg", "friction", "stiffness_n_per_mm", "width_mm", "surface_modulus_mpa")
"""What an object's `[objects.NAME.ranges]` table may give a range for: a run's variation draws within it."""


@dataclass(frozen=True)
class ObjectSpec:
    """One object as both grippers hold it (axes: length through the grasp points, width squeezed)."""

    name: str
    description: str
    shape: str
    length_mm: float
    width_mm: float
    height_mm: float
    mass_kg: float
    stiffness_n_per_mm: float
    friction: float
    damage_force_n: float
    com_offset_mm: float
    curvature_radius_mm: float | None = None
    surface_modulus_mpa: float = math.inf
    """Young's modulus of the object's surface where the gel presses it (local contact); inf: rigid."""
    kinetic_friction: float | None = None
    """Kinetic friction coefficient while the contact slides; None: `friction` times the gel's
    `kinetic_friction_ratio`."""
    texture: str = "smooth"
    """What the surface presses into the gel beyond its shape (`TEXTURES`; see `gripkit.sim.texture`)."""
    texture_relief_mm: float = 0.0
    """Depth of the surface relief (grain ridges, ink, a peel's veins, a foam's open cells)."""
    texture_pitch_mm: float = 0.0
    """Spacing of the relief's features."""
    texture_contact_radius_mm: float = 0.0
    """A cellular surface's strut tips, which press the gel as small loaded discs (texture "cells" only)."""
    grain_length_mm: float = 0.0
    grain_width_mm: float = 0.0
    """A bag's grains (beans, peas), as felt through it: their size in the patch."""
    grain_radius_mm: float = 0.0
    """Curvature of a grain's convex back: each grain in the patch presses the gel as a rigid sphere."""
    ranges: tuple[tuple[str, float, float], ...] = ()
    """(key, low, high) for each key of `VARIED_KEYS` a run may vary; the nominal value lies inside."""

    @property
    def weight_n(self) -> float:
        return self.mass_kg * 9.81

    @property
    def is_empty(self) -> bool:
        """The "empty" entry: no object, the fingers close on air."""
        return self.shape == "none"

    def kinetic_mu(self, gel: GelSpec) -> float:
        """The kinetic friction coefficient against this gel: the entry's own, else the gel's ratio of it."""
        if self.kinetic_friction is not None:
            return min(self.kinetic_friction, self.friction)
        return self.friction * gel.kinetic_friction_ratio

    def range_of(self, key: str) -> tuple[float, float] | None:
        """The stated range of one varied key, or None where the catalog states none (the value is fixed)."""
        for name, low, high in self.ranges:
            if name == key:
                return low, high
        return None

    def with_values(self, **values: float) -> ObjectSpec:
        """This object with some of its numbers replaced (a run's variation)."""
        return replace(self, **values)


@dataclass(frozen=True)
class GelSpec:
    """The GelSight Mini elastomer and the pad the camera sees (its frame at `frame_*_px`)."""

    stiffness_n_per_mm: float = param(help="Finger-level normal stiffness.", unit="N/mm", low=0, low_open=True)
    """Finger-level normal stiffness with the whole visible pad pressed (a smaller patch is proportionally
    softer): what the grip mechanics use for force against opening. The imprint comes from the modulus."""
    youngs_modulus_mpa: float = param(help="The elastomer's modulus.", unit="MPa", low=0, low_open=True)
    """The elastomer's modulus: what the contact model (`gripkit.sim.contact`) turns forces into imprints with."""
    face_tilt_deg: float = param(help="A block face's tilt off the pad.", unit="degrees", low=0, high=5)
    """How far a block's face sits off parallel to the pad: it first touches along one edge."""
    thickness_mm: float = param(help="Gel thickness.", unit="mm", low=0, low_open=True)
    max_indentation_mm: float = param(help="Deepest indentation (below the thickness).", unit="mm", low=0,
                                      low_open=True)
    bottom_out_factor: float = param(help="Stiffening once bottomed out.", low=1)
    kinetic_friction_ratio: float = param(help="Kinetic over static friction (kinetic never exceeds static).",
                                          low=0, high=1, low_open=True)
    """Kinetic over static friction of an object sliding on the gel, where its entry gives no kinetic value."""
    mm_per_px: float = param(help="Pad size of a pixel.", unit="mm", low=0, low_open=True)
    frame_width_px: int = param(help="Frame width.", unit="px", low=1, high=10_000)
    frame_height_px: int = param(help="Frame height.", unit="px", low=1, high=10_000)

    @property
    def pad_length_mm(self) -> float:
        """The visible pad along the object's length (the image x axis)."""
        return self.frame_width_px * self.mm_per_px

    @property
    def pad_height_mm(self) -> float:
        """The visible pad along gravity (the image y axis)."""
        return self.frame_height_px * self.mm_per_px


@dataclass(frozen=True)
class Catalog:
    """A loaded catalog file: its objects by name and its gel."""

    path: Path
    objects: dict[str, ObjectSpec]
    gel: GelSpec

    def get(self, name: str) -> ObjectSpec:
        """The named object; an unknown name lists the valid ones."""
        try:
            return self.objects[name]
        except KeyError:
            import difflib

            valid = sorted(self.objects)
            near = difflib.get_close_matches(name, valid, n=3, cutoff=0.5)
            hint = f"; did you mean {' or '.join(near)}?" if near else ""
            raise UsageError(
                f"unknown object {name!r} in {self.path.name}{hint} (valid objects: {', '.join(valid)})"
            ) from None


_GRAIN_KEYS = {"grain_length_mm", "grain_width_mm", "grain_radius_mm"}
_OPTIONAL_OBJECT_KEYS = {"curvature_radius_mm", "surface_modulus_mpa", "ranges", "kinetic_friction", "texture",
                         "texture_relief_mm", "texture_pitch_mm", "texture_contact_radius_mm", *_GRAIN_KEYS}
_OBJECT_KEYS = {f.name for f in fields(ObjectSpec)} - {"name"}


def load_catalog(path: Path | str | None = None) -> Catalog:
    """Read and check a catalog file (the packaged one by default)."""
    path = Path(path) if path is not None else DEFAULT_CATALOG
    if path == DEFAULT_CATALOG:
        return _default_catalog()
    return _read_catalog(path)


def catalog_for(extra: Path | str | None = None) -> Catalog:
    """The packaged catalog, with a lab's own objects beside its own (`--catalog FILE`: [objects.*] tables in the
    packaged schema, no [gel]: the gel is the sensor's). A name the packaged catalog already has is refused."""
    shipped = _default_catalog()
    if extra is None:
        return shipped
    path = Path(extra)
    data = _read_toml(path)
    where = path.name
    unknown = set(data) - {"objects"}
    if unknown:
        raise ConfigError(f"{unknown_key(where, '', sorted(unknown)[0], ['objects'])}: a lab catalog holds "
                          "[objects.NAME] tables only (the gel is the packaged catalog's)")
    table = _table(data, "objects", where)
    if not table:
        raise ConfigError(f"{where}: [objects] has no entries")
    clash = sorted(set(table) & set(shipped.objects))
    if clash:
        raise ConfigError(f"{where}: [objects.{clash[0]}] is a packaged object; give yours another name")
    objects = {name: _parse_object(name, _table(table, name, where, "objects."), where) for name in table}
    return Catalog(path=path, objects={**shipped.objects, **objects}, gel=shipped.gel)


def get_object(name: str, catalog: Path | str | None = None) -> ObjectSpec:
    """The named object from the packaged catalog (and a lab's, `catalog_for`); `UsageError` listing the valid
    names if unknown."""
    return catalog_for(catalog).get(name)


def default_gel() -> GelSpec:
    """The GelSight Mini gel from the packaged catalog."""
    return load_catalog().gel


@cache
def _default_catalog() -> Catalog:
    return _read_catalog(DEFAULT_CATALOG)


CATALOG_FILE = FileKind("an object catalog", MAX_CATALOG_BYTES, ConfigError)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return read_toml(path, CATALOG_FILE)  # the bounded reader: a FIFO, /dev/zero or a deep nest is refused
    except FileNotFoundError:
        raise ConfigError(f"object catalog {path} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"object catalog {path} cannot be read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"object catalog {path} is not valid TOML: {' '.join(str(exc).split())}") from None


def _read_catalog(path: Path) -> Catalog:
    data = _read_toml(path)
    where = path.name
    unknown = set(data) - {"gel", "objects"}
    if unknown:
        raise ConfigError(unknown_key(where, "", sorted(unknown)[0], ["gel", "objects"]))
    gel_table = _table(data, "gel", where)
    objects_table = _table(data, "objects", where)
    if not objects_table:
        raise ConfigError(f"{where}: [objects] has no entries")
    objects = {name: _parse_object(name, _table(objects_table, name, where, "objects."), where)
               for name in objects_table}
    return Catalog(path=path, objects=objects, gel=_parse_gel(gel_table, where))


def _table(data: dict[str, Any], key: str, where: str, prefix: str = "") -> dict[str, Any]:
    value = data.get(key)
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: [{prefix}{key}] is missing or not a table")
    return value


def _check_keys(table: dict[str, Any], required: set[str], optional: set[str], where: str) -> None:
    source, _, prefix = where.rpartition(": ")
    unknown = set(table) - required - optional
    if unknown:
        raise ConfigError(unknown_key(source, prefix + ".", sorted(unknown)[0], sorted(required | optional)))
    missing = required - set(table)
    if missing:
        raise ConfigError(f"{source}: missing key {prefix}.{sorted(missing)[0]}")


_POSITIVE = Param(float, low=0, low_open=True)
_NOT_NEGATIVE = Param(float, low=0)
_ANY = Param(float)
_TEXT = Param(str)
_SHAPE = Param(str, choices=SHAPES)
_TEXTURE = Param(str, choices=TEXTURES)


def _number(table: dict[str, Any], key: str, where: str, *, positive: bool) -> float:
    """An object's number: positive, or (the empty entry's, which has nothing to measure) at least zero."""
    return (_POSITIVE if positive else _NOT_NEGATIVE).check(table[key], f"{where}.{key}", ConfigError)


def _parse_gel(table: dict[str, Any], file: str) -> GelSpec:
    gel = GelSpec(**read_table(GelSpec, table, file, "gel."))
    if gel.max_indentation_mm >= gel.thickness_mm:
        raise ConfigError(f"{file}: gel.max_indentation_mm must be less than gel.thickness_mm ({gel.thickness_mm:g}), "
                          f"got {gel.max_indentation_mm:g}")
    return gel


def _parse_object(name: str, table: dict[str, Any], file: str) -> ObjectSpec:
    where = f"{file}: objects.{name}"
    _check_keys(table, _OBJECT_KEYS - _OPTIONAL_OBJECT_KEYS, _OPTIONAL_OBJECT_KEYS, where)
    description = _TEXT.check(table["description"], f"{where}.description", ConfigError)
    shape = _SHAPE.check(table["shape"], f"{where}.shape", ConfigError)
    empty = shape == "none"
    positive = not empty  # the empty entry has nothing to measure: zeros are its honest values
    values = {
        key: _number(table, key, where, positive=positive)
        for key in ("length_mm", "width_mm", "height_mm", "mass_kg", "stiffness_n_per_mm", "friction",
                    "damage_force_n")
    }
    com = _ANY.check(table["com_offset_mm"], f"{where}.com_offset_mm", ConfigError)
    if abs(com) > values["length_mm"] / 2:
        raise ConfigError(f"{where}.com_offset_mm ({com:g}) lies outside the object's half length")
    radius = None
    if "curvature_radius_mm" in table:
        radius = _number(table, "curvature_radius_mm", where, positive=True)
    if shape == "cylinder" and radius is None:
        raise ConfigError(f"{where}: a cylinder needs key 'curvature_radius_mm'")
    modulus = math.inf
    if "surface_modulus_mpa" in table:
        modulus = _number(table, "surface_modulus_mpa", where, positive=True)
    grains = {k: _number(table, k, where, positive=True) for k in sorted(_GRAIN_KEYS & set(table))}
    if shape == "bag" and len(grains) != len(_GRAIN_KEYS):
        raise ConfigError(f"{where}: a bag needs keys {', '.join(sorted(_GRAIN_KEYS))} (the grains felt through it)")
    if shape != "bag" and grains:
        raise ConfigError(f"{where}.{sorted(grains)[0]} is for bags only")
    kinetic = None
    if "kinetic_friction" in table:
        kinetic = _number(table, "kinetic_friction", where, positive=True)
        if kinetic > values["friction"]:
            raise ConfigError(f"{where}.kinetic_friction ({kinetic:g}) must not exceed 'friction' "
                              f"({values['friction']:g}): kinetic friction never exceeds static")
    spec = ObjectSpec(name=name, description=description.strip(), shape=shape, com_offset_mm=float(com),
                      curvature_radius_mm=radius, surface_modulus_mpa=modulus, kinetic_friction=kinetic,
                      **_parse_texture(table, where), **grains, **values)
    return replace(spec, ranges=_parse_ranges(table.get("ranges"), spec, where))


def _parse_texture(table: dict[str, Any], where: str) -> dict[str, Any]:
    """The texture keys: a kind of `TEXTURES`; all but "smooth" need a relief and a pitch, "cells" a contact
    radius too (smaller than the pitch)."""
    kind = _TEXTURE.check(table.get("texture", "smooth"), f"{where}.texture", ConfigError)
    keys = {"texture_relief_mm", "texture_pitch_mm"} | ({"texture_contact_radius_mm"} if kind == "cells" else set())
    if kind == "smooth":
        keys = set()
    given = {k for k in ("texture_relief_mm", "texture_pitch_mm", "texture_contact_radius_mm") if k in table}
    if given - keys:
        raise ConfigError(f"{where}.{sorted(given - keys)[0]} does not apply to texture {kind!r}")
    if keys - given:
        raise ConfigError(f"{where}: texture {kind!r} needs key {sorted(keys - given)[0]!r}")
    values = {k: _number(table, k, where, positive=True) for k in keys}
    if values.get("texture_contact_radius_mm", 0.0) * 2 >= values.get("texture_pitch_mm", math.inf):
        raise ConfigError(f"{where}.texture_contact_radius_mm must be under half of 'texture_pitch_mm'")
    return {"texture": kind, **values}


def _parse_ranges(table: Any, spec: ObjectSpec, where: str) -> tuple[tuple[str, float, float], ...]:
    """`[objects.NAME.ranges]`: key = [low, high] for keys of `VARIED_KEYS`, around the nominal value."""
    if table is None:
        return ()
    where = f"{where}.ranges"
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a table of key = [low, high]")
    ranges = []
    for key, value in table.items():
        if key not in VARIED_KEYS:
            source, _, prefix = where.rpartition(": ")
            raise ConfigError(unknown_key(source, prefix + ".", key, list(VARIED_KEYS)))
        ok = isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in value
        )
        nominal = getattr(spec, key)
        if not ok or not value[0] <= nominal <= value[1]:
            raise ConfigError(
                f"{where}.{key} must be [low, high], positive numbers around the nominal {nominal:g}, "
                f"got {value!r}"
            )
        ranges.append((key, float(value[0]), float(value[1])))
    return tuple(ranges)
