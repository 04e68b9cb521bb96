"""Wall time of whole trials on the simulated rig, and memory over many trials.

    .venv/bin/python benches/bench_collect.py [--trials N] [--material foam]

Runs the real collection (driver over TCP to the emulated grippers, rendered sensors, PNG writer) in this
process, one trial at a time, and prints the wall time per trial (median and worst), the simulated-to-wall
time ratio, and the resident memory after each block of trials. Target: one trial <= 5 s wall;
memory flat over 100 trials (`--trials 100`).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.dataset.protocol import load_materials
from gripkit.sim.rig import build_sim_rig


def rss_mb() -> float:
    """Current resident set size (Linux /proc), in MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--material", default="foam")
    args = parser.parse_args()
    preset = load_materials()[args.material]
    rig = build_sim_rig(preset.sim_object)
    walls: list[float] = []
    sims: list[float] = []
    memory: list[tuple[int, float]] = [(0, rss_mb())]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "dataset"
        try:
            for number in range(args.trials):
                request = CollectionRequest(material=args.material, out=out, trials=1, seed=1, resume=number > 0)
                sim_start, wall_start = rig.clock.now(), time.perf_counter()
                run_collection(rig, request)
                walls.append(time.perf_counter() - wall_start)
                sims.append(rig.clock.now() - sim_start)
                if (number + 1) % max(1, args.trials // 10) == 0 or number + 1 == args.trials:
                    memory.append((number + 1, rss_mb()))
        finally:
            rig.close()
    print(f"collection on the simulated rig, material {args.material}, {args.trials} trial(s) of 4 x 25 pairs")
    print(f"  wall time per trial: median {statistics.median(walls):.2f} s, worst {max(walls):.2f} s "
          f"(target <= 5 s)")
    print(f"  simulated time per trial: {statistics.median(sims):.1f} s -> "
          f"{statistics.median(sims) / statistics.median(walls):.1f}x faster than real time")
    print(f"  pairs per second written: {100 / statistics.median(walls):.0f}")
    print("  resident memory (trials done: MB): " + ", ".join(f"{n}: {mb:.0f}" for n, mb in memory))
    growth = memory[-1][1] - memory[1][1] if len(memory) > 2 else 0.0
    print(f"  growth after the first trial: {growth:+.1f} MB over {args.trials - 1} trial(s)")


if __name__ == "__main__":
    main()
