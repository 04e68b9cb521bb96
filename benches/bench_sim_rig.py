"""How fast the simulated rig runs against the wall clock: free-running, and when asked for real time.

    .venv/bin/python benches/bench_sim_rig.py [--seconds S]

The workload is what collection and control do: both grippers commanded every frame through the real driver
(FC23 over TCP to the emulated grippers), both sensors read at 25 fps (rendered from the shared world).
Prints simulated seconds per wall second for the free-running `SimClock` (target >= 5x) and for
`realtime=True` (target: exactly 1x), side by side in one process.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gripkit.sim.rig import build_sim_rig

FRAME_S = 1 / 25


def run(realtime: bool, sim_seconds: float) -> tuple[float, float, int]:
    """Drive the rig for `sim_seconds` of its own time; return (simulated s, wall s, frame pairs read)."""
    rig = build_sim_rig("wood_block", realtime=realtime)
    try:
        counters = [-1, -1]
        start_sim, start_wall = rig.clock.now(), time.perf_counter()
        pairs = 0
        while rig.clock.now() - start_sim < sim_seconds:
            t = rig.clock.now() - start_sim
            for agent, gripper in enumerate(rig.grippers):
                gripper.move(38.0 + 1.5 * math.sin(2 * math.pi * 0.5 * t + agent), speed_mm_s=40)
            for i, sensor in enumerate(rig.sensors):
                counters[i] = sensor.read_next(counters[i], timeout_s=1.0).counter
            pairs += 1
        return rig.clock.now() - start_sim, time.perf_counter() - start_wall, pairs
    finally:
        rig.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"simulated rig, {args.seconds:g} simulated seconds per run (2 grippers + 2 sensors at 25 fps)")
    for realtime in (False, True):
        sim_s, wall_s, pairs = run(realtime, args.seconds)
        label = "real time (RealClock)" if realtime else "free-running (SimClock)"
        print(f"  {label:26s} {sim_s:6.2f} sim s in {wall_s:6.2f} wall s -> {sim_s / wall_s:5.2f}x, "
              f"{pairs / wall_s:6.1f} frame pairs per wall second")


if __name__ == "__main__":
    main()
