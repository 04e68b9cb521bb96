"""Samples in memory: one row per frame of a complete sub-trial, all agents' inputs and targets side by side.

Images are prepared once with the runtime's own `Preprocessing.resize` (kept as uint8 for a backbone trained
end to end, normalised per batch with `Preprocessing.normalise`), or turned into frozen-backbone features
once (through the feature cache). For an encoder fed the frame minus the no-contact reference, each trial's
references are kept once (resized) and each row points at its agents' ones. Rows keep their trial key, so
that any split is by trial.
"""

from __future__ import annotations

import hashlib
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from gripkit.control.encoder import Preprocessing
from gripkit.errors import DataError
from gripkit.train.data import SubTrialData
from gripkit.train.features import image_key

FeatureFn = Callable[[list[np.ndarray], list[bytes], np.ndarray | None], np.ndarray]
"""(resized frames, their content keys, each frame's reference offsets or None) → (n, F) features; see
`trainer.frozen_features`."""


@dataclass(frozen=True)
class SampleSet:
    """Column arrays, one row per sample; `inputs` is (n, agents, H, W, 3) uint8 or (n, agents, F) float32."""

    inputs: np.ndarray
    opening_mm: np.ndarray
    velocity_mm_s: np.ndarray
    target_mm: np.ndarray
    trial_key: np.ndarray
    material: np.ndarray
    sub_trial: np.ndarray
    frame: np.ndarray
    data_hash: str
    references: np.ndarray | None = None
    """(R, H, W, 3) uint8 resized no-contact references (difference input, end to end), else None."""
    reference_row: np.ndarray | None = None
    """(n, agents) index into `references` of each row's agents' references."""

    @property
    def agents(self) -> int:
        return int(self.target_mm.shape[1])

    def __len__(self) -> int:
        return int(self.target_mm.shape[0])

    def take(self, rows: np.ndarray) -> SampleSet:
        return replace(
            self,
            inputs=self.inputs[rows],
            opening_mm=self.opening_mm[rows],
            velocity_mm_s=self.velocity_mm_s[rows],
            target_mm=self.target_mm[rows],
            trial_key=self.trial_key[rows],
            material=self.material[rows],
            sub_trial=self.sub_trial[rows],
            frame=self.frame[rows],
            reference_row=None if self.reference_row is None else self.reference_row[rows],
        )

    def per_agent(self) -> SampleSet:
        """Each agent's frames as samples of their own: what a single-agent model learns from a two-agent rig
        (the runtime runs one single-agent model on each gripper). Trial keys are kept, so splits stay by trial."""
        n, na = len(self), self.agents
        if na == 1:
            return self

        def split(a: np.ndarray) -> np.ndarray:
            return a.reshape(n * na, 1, *a.shape[2:])

        def repeat(a: np.ndarray) -> np.ndarray:
            return np.repeat(a, na, axis=0)

        return SampleSet(
            inputs=split(self.inputs),
            opening_mm=split(self.opening_mm),
            velocity_mm_s=split(self.velocity_mm_s),
            target_mm=split(self.target_mm),
            trial_key=repeat(self.trial_key),
            material=repeat(self.material),
            sub_trial=repeat(self.sub_trial),
            frame=repeat(self.frame),
            data_hash=self.data_hash,
            references=self.references,
            reference_row=None if self.reference_row is None else self.reference_row.reshape(n * na, 1),
        )


PREFETCH = 4
"""Sub-trials decoded ahead on a second thread (PNG decoding releases the GIL): loading is decode-bound."""


def _prefetched(subs: Sequence[SubTrialData]) -> Iterator[tuple[SubTrialData, list[tuple[np.ndarray, ...]]]]:
    """Each sub-trial with its images, in order, at most PREFETCH loaded ahead (memory stays bounded)."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        pending: deque = deque()
        for sub in subs:
            pending.append((sub, pool.submit(sub.load_images)))
            if len(pending) > PREFETCH:
                head, future = pending.popleft()
                yield head, future.result()
        while pending:
            head, future = pending.popleft()
            yield head, future.result()


def build_samples(
    subs: Sequence[SubTrialData],
    preprocessing: Preprocessing,
    *,
    features: FeatureFn | None = None,
    on_sub_trial: Callable[[int, int], None] | None = None,
) -> SampleSet:
    """Load every sub-trial's frames once and keep what training needs (resized frames or their features).

    The data hash covers every image's content key (and its reference's), opening, velocity and target in
    order: the model card's `training_data_hash`, equal for equal data whatever folder or pack it came from."""
    inputs: list[np.ndarray] = []
    digest = hashlib.sha256()
    columns: dict[str, list] = {k: [] for k in ("opening", "velocity", "target", "trial", "material", "sub", "frame")}
    references = _References(preprocessing)
    rows_of_references: list[np.ndarray] = []
    for done, (sub, pairs) in enumerate(_prefetched(subs), start=1):
        if len(pairs) != sub.frames:
            raise DataError(f"{sub.trial_key} sub-trial {sub.sub_trial}: {len(pairs)} images for {sub.frames} frames")
        flat = [image for pair in pairs for image in pair]
        _check_sizes(sub, flat, preprocessing)
        keys = [image_key(image) for image in flat]
        resized = [preprocessing.resize(image, i) for i, image in enumerate(flat)]
        agents = len(pairs[0])
        offsets = None
        if preprocessing.needs_references:
            indices, ref_keys = references.of(sub)
            rows_of_references.append(np.tile(indices, (sub.frames, 1)))
            keys = [hashlib.blake2b(key + ref_keys[i % agents], digest_size=len(key)).digest()
                    for i, key in enumerate(keys)]
            if features is not None:  # the frozen backbone sees each frame minus its agent's reference
                own = preprocessing.reference_offsets([references.resized[i] for i in indices])
                offsets = np.tile(own, (sub.frames, 1, 1, 1))
        if features is None:
            block = np.stack(resized).reshape(sub.frames, agents, *resized[0].shape)
        else:
            block = features(resized, keys, offsets).reshape(sub.frames, agents, -1)
        inputs.append(block)
        for key in keys:
            digest.update(key)
        for array in (sub.opening_mm, sub.velocity_mm_s, sub.target_mm):
            digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        columns["opening"].append(sub.opening_mm)
        columns["velocity"].append(sub.velocity_mm_s)
        columns["target"].append(sub.target_mm)
        columns["trial"] += [sub.trial_key] * sub.frames
        columns["material"] += [sub.material] * sub.frames
        columns["sub"] += [sub.sub_trial] * sub.frames
        columns["frame"] += list(range(sub.frames))
        if on_sub_trial is not None:
            on_sub_trial(done, len(subs))
    end_to_end = preprocessing.needs_references and features is None
    return SampleSet(
        inputs=np.concatenate(inputs),
        opening_mm=np.concatenate(columns["opening"]),
        velocity_mm_s=np.concatenate(columns["velocity"]),
        target_mm=np.concatenate(columns["target"]),
        trial_key=np.array(columns["trial"]),
        material=np.array(columns["material"]),
        sub_trial=np.array(columns["sub"]),
        frame=np.array(columns["frame"]),
        data_hash=digest.hexdigest(),
        references=np.stack(references.resized) if end_to_end else None,
        reference_row=np.concatenate(rows_of_references).astype(np.int32) if end_to_end else None,
    )


def _check_sizes(sub: SubTrialData, images: list[np.ndarray], preprocessing: Preprocessing) -> None:
    """Refuse frames smaller than the network's input: resizing them up would invent the detail it learns."""
    height, width = preprocessing.image_size
    for image in images:
        shape = getattr(image, "shape", ())
        if len(shape) != 3 or shape[2] != 3:
            raise DataError(f"{sub.trial_key} sub-trial {sub.sub_trial}: an image of shape {shape}, not RGB")
        if shape[0] < height or shape[1] < width:
            raise DataError(
                f"{sub.trial_key} sub-trial {sub.sub_trial}: frames are {shape[1]}x{shape[0]} px, smaller than the "
                f"network's {width}x{height} input (give a smaller image size, or record at the sensor's size)",
                settings=("a smaller image size",),
            )


class _References:
    """Each trial's no-contact references, loaded once per trial and resized: (indices per agent, keys)."""

    def __init__(self, preprocessing: Preprocessing) -> None:
        self.preprocessing = preprocessing
        self.resized: list[np.ndarray] = []
        self._keys: list[bytes] = []
        self._of_trial: dict[str, np.ndarray] = {}

    def of(self, sub: SubTrialData) -> tuple[np.ndarray, list[bytes]]:
        if sub.trial_key not in self._of_trial:
            if sub.load_references is None:
                raise DataError(
                    f"{sub.trial_key} has no no-contact reference frames: the encoder input difference needs every "
                    "trial's (a LeTac import has them only where its source has empty trials)",
                    settings=("the encoder input difference",),
                )
            images = list(sub.load_references())
            _check_sizes(sub, images, self.preprocessing)
            start = len(self.resized)
            self.resized += [self.preprocessing.resize(image, i, "reference") for i, image in enumerate(images)]
            self._keys += [image_key(image) for image in images]
            self._of_trial[sub.trial_key] = np.arange(start, len(self.resized))
        indices = self._of_trial[sub.trial_key]
        return indices, [self._keys[i] for i in indices]
