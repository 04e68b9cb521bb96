"""Rows of a sample set as tensors on the training device: frames normalised by the runtime's own
preprocessing (minus their no-contact reference where the encoder takes the difference), or cached features;
openings, velocities and targets in float64.

A training batch may also carry the learning options: the fed velocity drawn U(±1 mm/s) instead of the
measured one (LeTac-MPC's), and image augmentation for a backbone trained end to end (per-sample channel
gains and sensor noise; with `all`, shifts of a pixel or two, applied to the network input, so that a frame
and its reference move together). Their randomness comes from (seed, epoch) alone, so a resumed run draws
what the stopped one would have; validation batches never have either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from gripkit.control.encoder import Preprocessing
from gripkit.train.samples import SampleSet
from gripkit.train.settings import RANDOM_VELOCITY_MM_S, Augment, FedVelocity

GAIN = 0.10
"""Per-sample, per-channel gain U(1 ± GAIN): LED brightness and gel ageing between sessions."""
SHIFT_FRACTION = 0.02
"""Shifts up to this fraction of the side (at least 1 px), edges replicated: where the contact lands."""
NOISE_GREY = 2.0
"""Sensor noise, σ in grey levels of 0..255."""
NOISE_BANK = 64
"""Noise fields drawn once (from a fixed seed) and picked per sample with a random sign: drawing 19 million
normal numbers per batch at 112 px doubled the cost of an epoch."""


@dataclass
class Draws:
    """The randomness of one epoch's training batches, drawn on the CPU whatever the device."""

    rng: np.random.Generator

    @classmethod
    def of(cls, seed: int, epoch: int) -> Draws:
        return cls(np.random.default_rng([seed, epoch, 1]))


class Batcher:
    """Rows → (inputs, p, v, target) on `device`."""

    def __init__(
        self,
        samples: SampleSet,
        preprocessing: Preprocessing,
        *,
        frozen: bool,
        device: torch.device,
        velocity: FedVelocity = FedVelocity.MEASURED,
        augment: Augment = Augment.NONE,
    ) -> None:
        self.samples = samples
        self.preprocessing = preprocessing
        self.frozen = frozen
        self.device = device
        self.velocity = velocity
        self.augment = Augment.NONE if frozen else Augment(augment)  # cached features: computed once
        self._offsets = (
            preprocessing.reference_offsets(list(samples.references))
            if samples.references is not None and not frozen else None
        )
        self._noise_sigma = NOISE_GREY / (255.0 * float(np.mean(preprocessing.std)))
        self._noise: torch.Tensor | None = None

    def get(
        self, rows: np.ndarray, draws: Draws | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The batch of `rows`; `draws` (training only) brings the random velocity and augmentation."""
        s = self.samples
        if self.frozen:
            inputs = torch.from_numpy(np.ascontiguousarray(s.inputs[rows], dtype=np.float32)).to(self.device)
        else:
            frames = s.inputs[rows]
            batch, agents = frames.shape[:2]
            flat_frames = frames.reshape(batch * agents, *frames.shape[2:])
            offsets = None
            if self._offsets is not None:
                offsets = self._offsets[s.reference_row[rows].reshape(-1)]
            augment = self.augment if draws is not None else Augment.NONE
            normalised = self.preprocessing.normalise(flat_frames, None, offsets)
            if augment is Augment.ALL:
                normalised = _shifted(normalised, draws.rng)  # type: ignore[union-attr]
            flat = torch.from_numpy(normalised).to(self.device)
            if augment is not Augment.NONE:
                flat = self._gain_and_noise(flat, draws)  # type: ignore[arg-type]
            inputs = flat.reshape(batch, agents, *flat.shape[1:])
        velocity = s.velocity_mm_s[rows]
        if draws is not None and self.velocity is FedVelocity.RANDOM:
            velocity = draws.rng.uniform(-RANDOM_VELOCITY_MM_S, RANDOM_VELOCITY_MM_S, velocity.shape)
        return (
            inputs,
            torch.from_numpy(np.ascontiguousarray(s.opening_mm[rows], dtype=np.float64)).to(self.device),
            torch.from_numpy(np.ascontiguousarray(velocity, dtype=np.float64)).to(self.device),
            torch.from_numpy(np.ascontiguousarray(s.target_mm[rows], dtype=np.float64)).to(self.device),
        )

    def _gain_and_noise(self, images: torch.Tensor, draws: Draws) -> torch.Tensor:
        """Per image a gain per channel, then Gaussian noise (a field of the bank, with a random sign)."""
        n, channels = images.shape[:2]
        if self._noise is None or self._noise.shape[1:] != images.shape[1:]:
            bank = torch.Generator().manual_seed(0)
            self._noise = (self._noise_sigma * torch.randn((NOISE_BANK, *images.shape[1:]), generator=bank)).to(
                images.device)
        gains = draws.rng.uniform(1.0 - GAIN, 1.0 + GAIN, (n, channels, 1, 1)).astype(np.float32)
        picks = torch.from_numpy(draws.rng.integers(0, NOISE_BANK, n)).to(images.device)
        signs = torch.from_numpy(draws.rng.choice(np.array([-1.0, 1.0], np.float32), (n, 1, 1, 1)))
        images = images * torch.from_numpy(gains).to(images.device)
        return images.addcmul_(self._noise[picks], signs.to(images.device))


def _shifted(images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each (3, H, W) network input moved by a whole number of pixels (up to SHIFT_FRACTION of its side),
    edges replicated."""
    n, _, height, width = images.shape
    reach = max(1, int(round(SHIFT_FRACTION * min(height, width))))
    shifts = rng.integers(-reach, reach + 1, (n, 2)) + reach
    padded = np.pad(images, ((0, 0), (0, 0), (reach, reach), (reach, reach)), mode="edge")
    out = np.empty_like(images)
    for i, (dy, dx) in enumerate(shifts.tolist()):
        out[i] = padded[i, :, dy : dy + height, dx : dx + width]
    return out


def batches(order: np.ndarray, size: int) -> list[np.ndarray]:
    """Batches of `order`; a last batch of one row joins the previous one (batch norm needs two)."""
    out = [order[i : i + size] for i in range(0, len(order), size)]
    if len(out) > 1 and len(out[-1]) < 2:
        out[-2] = np.concatenate([out[-2], out.pop()])
    return out
