"""Train/validation split by whole trials (never by frame: frames of one trial are near duplicates), drawn per
material, so that every material with two trials or more is validated and the verdict can speak for each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from .samples import SampleSet


@dataclass(frozen=True)
class Split:
    """Which trials validate; recorded in the model card so that a run can be checked and repeated."""

    train_trials: tuple[str, ...]
    val_trials: tuple[str, ...]
    rule: str
    unvalidated: tuple[str, ...] = ()
    """Materials with a single trial: it trains, and nothing says how the model does on that material."""

    def rows(self, samples: SampleSet) -> tuple[np.ndarray, np.ndarray]:
        val = np.isin(samples.trial_key, np.array(self.val_trials))
        return np.flatnonzero(~val), np.flatnonzero(val)

    def to_json(self) -> dict:
        return {"rule": self.rule, "train_trials": list(self.train_trials), "val_trials": list(self.val_trials),
                "unvalidated_materials": list(self.unvalidated)}


def split_by_trial(
    samples: SampleSet, *, seed: int, val_fraction: float = 0.2, val_material: str | None = None
) -> Split:
    """A seeded split of each material's trials (round(fraction × trials), at least one of two or more, never
    all); with `val_material`, that whole material validates and none of it trains."""
    trials = sorted(set(samples.trial_key.tolist()))
    material_of = dict(zip(samples.trial_key.tolist(), samples.material.tolist(), strict=True))
    materials = sorted(set(material_of.values()))
    unvalidated: list[str] = []
    if val_material is not None:
        if val_material not in materials:
            raise UsageError(f"--val-material {val_material!r} is not in the data (materials: {', '.join(materials)})")
        val = [t for t in trials if material_of[t] == val_material]
        rule = f"material {val_material} held out"
    else:
        if not 0.0 < val_fraction < 1.0:
            raise UsageError(f"--val-fraction must lie between 0 and 1, got {val_fraction:g}")
        rng = np.random.default_rng(seed)
        val = []
        for material in materials:
            own = [t for t in trials if material_of[t] == material]
            count = min(len(own) - 1, max(1, int(round(val_fraction * len(own))))) if len(own) > 1 else 0
            if count == 0:
                unvalidated.append(material)
            val += [own[i] for i in rng.permutation(len(own))[:count]]
        val.sort()
        if not val:
            raise UsageError(
                f"{len(trials)} trial(s), none of a material with two or more: validation would be empty "
                "(record more trials, or hold a material out with --val-material)"
            )
        rule = f"{len(val)} of {len(trials)} trials, drawn per material, fraction {val_fraction:g}, seed {seed}"
    train = [t for t in trials if t not in set(val)]
    if not train:
        raise UsageError(f"holding out {val_material!r} leaves no trial to train on")
    return Split(tuple(train), tuple(val), rule, tuple(unvalidated))
