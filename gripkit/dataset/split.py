"""The train/validation split of a dataset, by whole trials, drawn per material: the one rule training and the
robomimic export both use, so the same dataset and seed validate on the same trials whichever reads it.

By trial, never by frame or sub-trial: the sub-trials of one trial share an object, a grasp and a seed, so a
validation score over trials also trained on would flatter the model. Per material, so that every material with
two trials or more is validated and a verdict can speak for each."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gripkit.errors import UsageError


@dataclass(frozen=True)
class Split:
    """Which trials validate; recorded in a model card or an export so that a split can be checked and repeated."""

    train_trials: tuple[str, ...]
    val_trials: tuple[str, ...]
    rule: str
    unvalidated: tuple[str, ...] = ()
    """Materials with a single trial: it trains, and nothing says how the model does on that material."""

    def rows(self, trial_of_row: Sequence[str] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(train, validation) row numbers of rows labelled by their trial's name."""
        val = np.isin(np.asarray(trial_of_row), np.array(self.val_trials))
        return np.flatnonzero(~val), np.flatnonzero(val)

    def to_json(self) -> dict:
        return {"rule": self.rule, "train_trials": list(self.train_trials), "val_trials": list(self.val_trials),
                "unvalidated_materials": list(self.unvalidated)}


def split_by_trial(
    material_of: Mapping[str, str], *, seed: int, val_fraction: float, val_material: str | None = None
) -> Split:
    """A seeded split of each material's trials (`material_of`: trial name → material): round(fraction × its
    trials), at least one of two or more, never all; a fraction of 0 validates nothing (the fraction and seed are
    the caller's settings: training's, or the export's). With `val_material`,
    that whole material validates and none of it trains.

    What cannot be had is refused, never clamped: a fraction outside 0..1, a validation asked for (fraction
    above 0) that no material can give, a held-out material not in the data, or nothing left to train on. A
    silent clamp would hand back a split other than the one asked for, and a score that validates nothing."""
    trials = sorted(material_of)
    materials = sorted(set(material_of.values()))
    if val_material is not None:
        if val_material not in materials:
            raise UsageError(f"validation material {val_material!r} is not in the data "
                             f"(materials: {', '.join(materials)})")
        val = [t for t in trials if material_of[t] == val_material]
        rule, unvalidated = f"material {val_material} held out", []
    else:
        val, unvalidated = _draw(trials, material_of, materials, seed, val_fraction)
        rule = f"{len(val)} of {len(trials)} trials, drawn per material, fraction {val_fraction:g}, seed {seed}"
    held = set(val)
    train = [t for t in trials if t not in held]
    if not train:
        raise UsageError(f"holding out {val_material!r} leaves no trial to train on")
    return Split(tuple(train), tuple(val), rule, tuple(unvalidated))


def _draw(
    trials: list[str], material_of: Mapping[str, str], materials: list[str], seed: int, fraction: float
) -> tuple[list[str], list[str]]:
    if not 0.0 <= fraction < 1.0:  # also NaN
        raise UsageError(f"the validation fraction must lie in 0..1 (0: validate nothing), got {fraction:g}")
    if fraction == 0.0:
        return [], []
    rng = np.random.default_rng(seed)
    val: list[str] = []
    unvalidated: list[str] = []
    for material in materials:
        own = [t for t in trials if material_of[t] == material]
        count = min(len(own) - 1, max(1, round(fraction * len(own)))) if len(own) > 1 else 0
        if count == 0:
            unvalidated.append(material)
        val += [own[i] for i in rng.permutation(len(own))[:count]]
    if not val:
        raise UsageError(
            f"{len(trials)} trial(s), none of a material with two or more: validation would be empty "
            "(record more trials, hold a material out, or ask for a fraction of 0)"
        )
    return sorted(val), unvalidated
