"""The train/valid split of an export, by trial: the sub-trials of one trial share an object, a grasp and a
seed, so a validation score over sub-trials of trials also trained on would flatter the model."""

from __future__ import annotations

import numpy as np


def split_by_trial(trials: list[str], valid_fraction: float, seed: int) -> tuple[set[str], set[str]]:
    """(train, valid) trial names: round(fraction × trials) drawn by `seed` for valid, at least one when the
    fraction is above 0 and there are two trials or more, never all of them."""
    names = sorted(set(trials))
    if valid_fraction <= 0 or len(names) < 2:
        return set(names), set()
    count = min(len(names) - 1, max(1, round(valid_fraction * len(names))))
    order = np.random.default_rng(seed).permutation(len(names))
    valid = {names[i] for i in order[:count]}
    return set(names) - valid, valid
