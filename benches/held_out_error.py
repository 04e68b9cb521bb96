"""Terminal error on simulated trials of another seed: collect, train on one seed's trials, test on another's.

    .venv/bin/python benches/held_out_error.py --work /tmp/heldout [--trials 3] [--test-trials 2] [--epochs 40]

Collects `--trials` trials of each training material with one seed and `--test-trials` with another (reusing a
work folder's datasets), trains a two-agent model on the first set with `gripkit train` (extra arguments after
`--` go to it), and predicts every frame of the second set through the runtime (`gripkit.replay`). It prints the
model's mean absolute terminal error beside two naive baselines fitted on the training set: a constant target
(the mean training target) and a constant displacement (the mean target minus opening, added to each frame's
opening), overall and per material, and the model's ratio to the better baseline.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

from gripkit.dataset import open_dataset
from gripkit.replay.predictions import predict_over_trial

MATERIALS = ("wood", "gel", "foam", "hard_rubber", "empty")
"""The paper's four blocks and empty (the issue's measurement)."""


def gripkit(work: Path, *args: str) -> None:
    print(f"$ gripkit {' '.join(args)}", flush=True)
    subprocess.run([sys.executable, "-m", "gripkit", *args], check=True, cwd=work)


def collect(work: Path, materials: tuple[str, ...], trials: int, seed: int, tag: str) -> list[str]:
    names = []
    for i, material in enumerate(materials):
        name = f"{tag}_{material}"
        if not (work / name).exists():
            gripkit(work, "collect", "--sim", "--material", material, "--trials", str(trials), "--seed",
                    str(seed + i), "--out", name, "--quiet")
        names.append(name)
    return names


def frames_of(work: Path, names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(openings, targets, material) of every frame of the complete sub-trials, both agents as rows."""
    openings, targets, materials = [], [], []
    for name in names:
        dataset = open_dataset(work / name)
        for trial in dataset.trials():
            for sub in trial.sub_trials():
                target = sub.targets_mm
                if target is None:
                    continue
                openings.append(np.array([r.measured_opening_mm for r in sub.frames]).reshape(-1))
                targets.append(target.reshape(-1))
                materials += [trial.material] * target.size
    return np.concatenate(openings), np.concatenate(targets), np.array(materials)


def predictions_of(work: Path, names: list[str], weights: Path) -> tuple[np.ndarray, ...]:
    """(terminal predictions, targets, openings, materials) of every labelled frame of the test set, one row per
    frame and agent, through the runtime's encoder and MPC."""
    predicted, targets, openings, materials = [], [], [], []
    for name in names:
        for trial in open_dataset(work / name).trials():
            run = predict_over_trial(trial, weights)
            keep = np.isfinite(run.label_mm).all(axis=1)
            predicted.append(run.plan_mm[keep, :, -1].reshape(-1))
            targets.append(run.label_mm[keep].reshape(-1))
            openings.append(run.opening_mm[keep].reshape(-1))
            materials += [trial.material] * int(keep.sum() * run.label_mm.shape[1])
    return tuple(np.concatenate(a) for a in (predicted, targets, openings)) + (np.array(materials),)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--test-trials", type=int, default=2)
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--test-seed", type=int, default=500)
    parser.add_argument("--epochs", type=int, default=40)
    parser.add_argument("--materials", default=",".join(MATERIALS))
    args, train_args = parser.parse_known_args()
    train_args = [a for a in train_args if a != "--"]
    args.work = args.work.resolve()
    args.work.mkdir(parents=True, exist_ok=True)
    materials = tuple(m for m in args.materials.split(",") if m)
    train_sets = collect(args.work, materials, args.trials, args.seed, "train")
    test_sets = collect(args.work, materials, args.test_trials, args.test_seed, "test")
    weights = args.work / "heldout" / "weights.npz"  # a run folder; its bundle is RUN/weights.npz
    if not weights.exists():
        gripkit(args.work, "train", *train_sets, "--out", str(weights.parent), "--backbone", "small",
                "--image-px", "64", "--lr", "1e-3", "--epochs", str(args.epochs), "--threads", "1", *train_args)
    open_train, target_train, _ = frames_of(args.work, train_sets)
    predicted, target_test, open_test, material_test = predictions_of(args.work, test_sets, weights)
    constant = np.full_like(target_test, target_train.mean())
    displaced = open_test + (target_train - open_train).mean()
    print(f"{'material':<14}{'model':>8}{'constant target':>17}{'constant displ.':>17}{'ratio':>8}")
    for name in (*materials, "overall"):
        rows = np.ones(len(target_test), bool) if name == "overall" else material_test == name
        model = np.abs(predicted[rows] - target_test[rows]).mean()
        baselines = [np.abs(b[rows] - target_test[rows]).mean() for b in (constant, displaced)]
        print(f"{name:<14}{model:8.3f}{baselines[0]:17.3f}{baselines[1]:17.3f}{model / min(baselines):8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
