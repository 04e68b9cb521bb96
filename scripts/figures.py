"""Regenerate the figure gallery in docs/figures/ from small simulated runs, through the commands a user runs.

    python scripts/figures.py [--out docs/figures] [--keep WORK]

Each figure is drawn by gripkit itself (`replay --plot`, `plot`, `train`'s loss curves, `evaluate --traces`)
from data recorded here on the simulated rig with fixed seeds, so the gallery shows what a user gets. Needs the
`train` extra (torch, matplotlib). Takes a few minutes on two cores.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def gripkit(*args: object, cwd: Path) -> None:
    """Run one gripkit command; a failure stops the script with the command's own message."""
    command = [sys.executable, "-m", "gripkit", *map(str, args)]
    print("$ gripkit " + " ".join(map(str, args)), flush=True)
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True)
    if done.returncode not in (0, 10, 11, 12, 13):  # run-controller's outcomes (RunExit) are finished runs
        sys.exit(f"gripkit {' '.join(map(str, args))} exited {done.returncode}:\n{done.stderr}")


def build(out: Path, work: Path) -> list[Path]:
    """Record, run, train and evaluate in `work`; the figures land in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "trial_wood.png": "a wood trial, the demo weights' predictions beside the labels",
        "trial_foam.png": "a foam trial: no current recorded, so no current panel",
        "run_pd.png": "a PD run on the wood block: command and opening only",
        "run_two_agent.png": "a two-agent run: the planned opening as well",
        "loss.png": "the loss curves of a short training run",
        "traces.png": "the paper's Fig. 4 from a small evaluation",
    }
    for name in figures:
        (out / name).unlink(missing_ok=True)
    gripkit("collect", "--sim", "--material", "wood", "--trials", "3", "--seed", "1", "--out", "wood", "-q", cwd=work)
    gripkit("collect", "--sim", "--material", "foam", "--trials", "2", "--seed", "2", "--out", "foam", "-q", cwd=work)
    gripkit("replay", "1", "--dataset", "wood", "--plot", out / "trial_wood.png", cwd=work)
    gripkit("replay", "1", "--dataset", "foam", "--plot", out / "trial_foam.png", cwd=work)
    for controller, name in (("pd", "run_pd.png"), ("two-agent", "run_two_agent.png")):
        log = work / f"{controller}.jsonl"
        gripkit("run-controller", "--sim", "--object", "wood_block", "--controller", controller, "--duration", "3",
                "--log", log, cwd=work)
        gripkit("plot", log, "--out", out / name, cwd=work)
    gripkit("train", "wood", "foam", "--out", "tiny.npz", "--epochs", "8", "--batch-size", "32", "--image-px", "48",
            "--val-fraction", "0.4", cwd=work)
    shutil.copyfile(work / "tiny.loss.png", out / "loss.png")
    gripkit("evaluate", "--sim", "--objects", "banana,pringles_can", "--controllers", "two-agent,pd", "--runs", "1",
            "--hold", "3", "--grasp-timeout", "10", "--jobs", "1", "--traces", out / "traces.png", cwd=work)
    return [out / name for name in figures]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="where the PNGs go")
    parser.add_argument("--keep", type=Path, help="record into this folder and keep it (default: a temporary one)")
    args = parser.parse_args()
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=False)
        written = build(args.out.resolve(), args.keep.resolve())
    else:
        with tempfile.TemporaryDirectory(prefix="gripkit-figures-") as work:
            written = build(args.out.resolve(), Path(work))
    for path in written:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
