"""Real LeTac-MPC GelSight frames beside synthetic GelSight Mini frames, as one PNG, with colour statistics.

    .venv/bin/python benches/compare_letac.py [--letac DIR] [--out FILE.png]

Top row: real frames (no contact, soft gel, hard rubber, a printed texture) from the LeTac sample.
Bottom row: synthetic frames of agent 1's sensor (no contact, gel block, hard rubber block, PVC pipe), both
grippers 1.5 mm inside the object's width. Prints, per tile, the mean and spread of each channel and the mean
absolute change from its row's no-contact frame. The LeTac sensor is not a Mini (its frames are yellow-green,
224x224, with a denser marker grid), so compare how contact shows, not the colours themselves.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
import numpy as np

from gripkit.clock import SimClock
from gripkit.sim.catalog import get_object
from gripkit.sim.snapshot import SETTLED_FRAME_INDEX
from gripkit.sim.tactile import TactileRenderer
from gripkit.sim.world import World

REPO = Path(__file__).resolve().parents[1]
REAL = (("empty", "no contact"), ("gel", "gel"), ("hard_rubber", "hard rubber"), ("3D_printing_1", "printed"))
SYNTHETIC = (("empty", "no contact"), ("gel_block", "gel block"), ("hard_rubber_block", "hard rubber"),
             ("pvc_pipe", "pvc pipe"))
TILE_HEIGHT = 240


def real_frames(letac: Path) -> list[np.ndarray]:
    frames = []
    for material, _ in REAL:
        paths = sorted(letac.glob(f"{material}/*/*.jpg"))
        if not paths:
            raise SystemExit(f"compare_letac: no frames for {material} under {letac}")
        frames.append(cv2.cvtColor(cv2.imread(str(paths[len(paths) // 2])), cv2.COLOR_BGR2RGB))
    return frames


def synthetic_frames(closure_mm: float = 1.5) -> list[np.ndarray]:
    renderer = TactileRenderer("SIM1-0001")
    frames = []
    for name, _ in SYNTHETIC:
        obj = get_object(name)
        world = World(obj, SimClock())
        for agent in (1, 2):
            world.attach_opening(agent, lambda _t, o=obj: max(0.0, o.width_mm - closure_mm))
        frames.append(renderer.render(world.state(1.0).agent(1), world.object, SETTLED_FRAME_INDEX).image)
    return frames


def tile(image: np.ndarray, label: str) -> np.ndarray:
    height, width = image.shape[:2]
    resized = cv2.resize(image, (round(width * TILE_HEIGHT / height), TILE_HEIGHT), interpolation=cv2.INTER_AREA)
    labelled = resized.copy()
    cv2.putText(labelled, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return labelled


def print_stats(title: str, frames: list[np.ndarray], labels: tuple[tuple[str, str], ...]) -> None:
    print(title)
    base = frames[0].astype(np.float64)
    for frame, (_, label) in zip(frames, labels, strict=True):
        pixels = frame.reshape(-1, 3).astype(np.float64)
        mean, spread = pixels.mean(axis=0), pixels.std(axis=0)
        change = np.abs(frame.astype(np.float64) - base).mean() if frame.shape == base.shape else float("nan")
        print(f"  {label:12s} mean RGB {mean.round(1)}  std RGB {spread.round(1)}  "
              f"change from no contact {change:5.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--letac", type=Path, default=REPO.parent / "shared" / "data" / "letac-sample")
    parser.add_argument("--out", type=Path, default=Path("compare_letac.png"))
    args = parser.parse_args()
    if not args.letac.is_dir():
        raise SystemExit(f"compare_letac: LeTac sample folder {args.letac} does not exist")
    real, synthetic = real_frames(args.letac), synthetic_frames()
    rows = [np.hstack([tile(f, f"real {label}") for f, (_, label) in zip(real, REAL, strict=True)]),
            np.hstack([tile(f, f"sim {label}") for f, (_, label) in zip(synthetic, SYNTHETIC, strict=True)])]
    width = max(r.shape[1] for r in rows)
    sheet = np.vstack([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows])
    if not cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise SystemExit(f"compare_letac: cannot write {args.out}")
    print_stats("real LeTac frames (224x224, not a Mini)", real, REAL)
    print_stats("synthetic GelSight Mini frames (320x240)", synthetic, SYNTHETIC)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
