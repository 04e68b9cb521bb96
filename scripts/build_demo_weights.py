"""Rebuild the demo weights that ship in `gripkit/control/bundle/demo/` from a seed, with gripkit's own commands.

    python scripts/build_demo_weights.py                      # collect, train both kinds, install
    python scripts/build_demo_weights.py --work /tmp/demo --no-install

Collects `--trials` trials of each training material on the simulated rig (`gripkit collect --sim`), trains a
two-agent and a single-agent model on them (`gripkit train` with its defaults but for TRAIN_ARGS), and copies
the bundles into the package. Every step is a CLI command, so
what this script does is what a user can do by hand. Needs the `train` extra (torch).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

MATERIALS = ("wood", "gel", "foam", "hard_rubber", "dowel", "soft_rod", "bag", "empty")
"""The paper's four training blocks and `empty`, with a dowel, a soft rod and a bag of peas so that each contact
shape of the simulated world is trained on (docs/simulator.md). The five test objects never enter training."""
KINDS = {"two-agent": "two_agent.npz", "single": "single.npz"}
PACKAGE_DIR = Path(__file__).resolve().parent.parent / "gripkit" / "control" / "bundle" / "demo"
TRAIN_ARGS = ("--threads", "1", "--image-px", "64")
"""The command's defaults (docs/training.md; the encoder fed the frame minus the sensor's no-contact reference)
except one torch thread, so that the same seed gives the same weights, and 64 px, the size at which the closed
loop was measured input against input (docs/training.md, "The encoder's input, judged in closed loop")."""


def gripkit(work: Path, *args: str) -> None:
    """Run a gripkit command in the work folder (so that the model card names datasets, not this machine's paths)."""
    print(f"$ (cd {work} && gripkit {' '.join(args)})", flush=True)
    subprocess.run([sys.executable, "-m", "gripkit", *args], check=True, cwd=work)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=Path("demo-weights-build"), help="Folder for data and runs.")
    parser.add_argument("--trials", type=int, default=8, help="Trials per material.")
    parser.add_argument("--epochs", type=int, default=40, help="Epochs (40: about 10 min a kind at 112 px on a "
                        "laptop CPU; the command's own default is 200 with early stopping).")
    parser.add_argument("--seed", type=int, default=0, help="Seeds collection (seed + material index) and training.")
    parser.add_argument("--kinds", default="two-agent,single")
    parser.add_argument("--no-install", action="store_true", help="Leave the bundles in --work.")
    args = parser.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        parser.error(f"unknown kind(s) {', '.join(unknown)}; use {', '.join(KINDS)}")
    args.work = args.work.resolve()
    args.work.mkdir(parents=True, exist_ok=True)
    datasets = []
    for i, material in enumerate(MATERIALS):
        if not (args.work / material).exists():
            gripkit(args.work, "collect", "--sim", "--material", material, "--trials", str(args.trials),
                    "--seed", str(args.seed + i), "--out", material, "--quiet")
        datasets.append(material)
    for kind in kinds:
        run = Path(KINDS[kind]).stem  # the run folder; its bundle is RUN/weights.npz
        bundle = args.work / run / "weights.npz"
        if not bundle.exists():
            epochs = ("--epochs", str(args.epochs))
            gripkit(args.work, "train", *datasets, "--kind", kind, *TRAIN_ARGS, *epochs, "--seed", str(args.seed),
                    "--out", run)
        if not args.no_install:
            PACKAGE_DIR.mkdir(exist_ok=True)
            shutil.copyfile(bundle, PACKAGE_DIR / KINDS[kind])
            print(f"installed {PACKAGE_DIR / KINDS[kind]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
