"""What training costs on this CPU: the trainer's own epoch over 8,000 pairs with the compact CNN at 112 and 64 px
(with and without augmentation), an epoch of head + MPC on cached features, and the rate at which a frozen
ResNet-18 caches features.

    .venv/bin/python benches/bench_train.py [--pairs 8000] [--threads 2]

Frames are synthetic uint8 images (the cost does not depend on their content); each epoch runs the same
code as `gripkit train` (batches drawn, normalised by the runtime's preprocessing, paper loss, Adam).
Per-batch times are printed as median and p99; the epoch as its total wall time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import p99

from gripkit.control.encoder import Preprocessing
from gripkit.train import backbones
from gripkit.train.batches import Batcher, Draws, batches
from gripkit.train.layer import MPCConstants, MPCLayer
from gripkit.train.model import Head, TactileModel, paper_loss
from gripkit.train.samples import SampleSet
from gripkit.train.settings import Augment


def samples(pairs: int, inputs: np.ndarray) -> SampleSet:
    rng = np.random.default_rng(0)
    opening = rng.uniform(30, 40, (pairs, 2))
    return SampleSet(
        inputs=inputs, opening_mm=opening, velocity_mm_s=rng.normal(0, 0.3, (pairs, 2)),
        target_mm=opening + rng.uniform(0, 2, (pairs, 2)), trial_key=np.array(["t"] * pairs),
        material=np.array(["wood"] * pairs), sub_trial=np.ones(pairs, int), frame=np.arange(pairs), data_hash="bench",
    )


def epoch(model: TactileModel, batcher: Batcher, pairs: int, batch_size: int) -> tuple[float, list[float]]:
    optimiser = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4, weight_decay=1e-4)
    model.train()
    steps: list[float] = []
    draws = Draws.of(0, 1)
    start = time.perf_counter()
    for rows in batches(np.random.default_rng(1).permutation(pairs), batch_size):
        t0 = time.perf_counter()
        inputs, p, v, target = batcher.get(rows, draws)
        loss = paper_loss(model(inputs, p, v), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        steps.append((time.perf_counter() - t0) * 1000.0)
    return time.perf_counter() - start, steps


def report(name: str, seconds: float, steps: list[float], target: str) -> None:
    print(f"| {name} | {seconds:.1f} s | {statistics.median(steps):.0f} ms | {p99(steps):.0f} ms | {target} |")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--pairs", type=int, default=8000)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--cache-images", type=int, default=256)
    parser.add_argument("--image-px", type=int, nargs="+", default=[112, 64], help="Sides of the end-to-end runs.")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{args.threads} thread(s), {args.pairs} pairs, batch {args.batch_size}\n")
    print("| what | epoch | batch median | batch p99 | target |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    cpu = torch.device("cpu")
    for px in args.image_px:
        pre = Preprocessing((px, px))
        frames = rng.integers(0, 256, (args.pairs, 2, px, px, 3), dtype=np.uint8)
        for augment in (Augment.NONE, Augment.PHOTOMETRIC, Augment.ALL):
            model = TactileModel(Head(128, 20), MPCLayer(MPCConstants()).double(), backbones.SmallCNN())
            batcher = Batcher(samples(args.pairs, frames), pre, frozen=False, device=cpu, augment=augment)
            seconds, steps = epoch(model, batcher, args.pairs, args.batch_size)
            what = "" if augment is Augment.NONE else f", augment {augment.value}"
            report(f"small CNN + MPC, {px} px, end to end{what}", seconds, steps, "≤ 30 s" if px == 112 else "")
        del frames
    pre = Preprocessing((112, 112))
    for name, width in (("resnet18", 512), ("resnet152", 2048)):
        features = rng.normal(size=(args.pairs, 2, width)).astype(np.float32)
        model = TactileModel(Head(width, 20), MPCLayer(MPCConstants()).double())
        batcher = Batcher(samples(args.pairs, features), pre, frozen=True, device=cpu)
        seconds, steps = epoch(model, batcher, args.pairs, args.batch_size)
        report(f"head + MPC on cached {name} features ({width})", seconds, steps, "≤ 2 s")
    backbone = backbones.Frozen(backbones.SPECS["resnet18"].build())
    images = torch.from_numpy(Preprocessing((224, 224)).normalise(
        rng.integers(0, 256, (args.cache_images, 224, 224, 3), dtype=np.uint8)
    ))
    start = time.perf_counter()
    for i in range(0, args.cache_images, 32):
        backbone(images[i : i + 32])
    rate = args.cache_images / (time.perf_counter() - start)
    print(f"\nfeature caching, frozen resnet18 at 224 px: {rate:.1f} images/s "
          f"({2 * 8000 / rate / 60:.1f} min for the 16,000 images of 8,000 pairs, once)")


if __name__ == "__main__":
    main()
