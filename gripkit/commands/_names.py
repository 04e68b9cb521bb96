"""The names a user types: a simulated object (a catalog object, or a material whose preset names one), a gripper
model."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

_log = logging.getLogger(__name__)


def object_name(name: str, catalog: Path | None = None) -> str:
    """`name` if the catalog (and a lab's, `catalog`) has it; else the object of the material preset of that name
    (`wood` is `wood_block`); else the catalog's own refusal, naming near matches and the valid names."""
    from gripkit.sim.catalog import catalog_for

    objects = catalog_for(catalog)
    if name in objects.objects:
        return name
    from gripkit.dataset.protocol import load_materials

    preset = load_materials().get(name)
    if preset is not None and preset.sim_object in objects.objects:
        # said with -v only: a note here would stand before a later check's one-line refusal
        _log.info(f"{name!r} is a material: grasping its object {preset.sim_object}")
        return preset.sim_object
    objects.get(name)  # raises, naming the valid objects
    return name


def object_names(text: str, catalog: Path | None = None) -> str:
    """A comma-separated list, each through `object_name`."""
    return ",".join(object_name(n.strip(), catalog) if n.strip() else n for n in text.split(","))


def check_model(model: str | None) -> None:
    """`--model` (None: not given) against the rig file's spec, in any case, as the codec's `model_profile` reads it."""
    from gripkit.errors import UsageError
    from gripkit.rig.bus import MODEL

    if model is not None and not MODEL.accepts(model.upper()):
        raise UsageError(MODEL.refusal("--model", model))


def renamed(old: str, new: str, old_value: Any, value: Any, why: str) -> Any:
    """An option's old spelling, kept one release as a hidden alias: its value if given, with a warning."""
    if old_value is None:
        return value
    _log.warning(f"{old} is now {new} ({why}); the old name goes in the next release")
    return old_value
