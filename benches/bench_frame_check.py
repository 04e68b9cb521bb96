"""Time `classify_frame` (the frame check the grasp confirmation, the validator and the routine's contact watch
call) per frame at 320x240, and show at which force each catalog object first reads CONTACT.

    .venv/bin/python benches/bench_frame_check.py [--seconds 2] [--cv-threads 1]

Frames come from a simulated sensor with all camera effects on (noise, MJPEG, as on the rig): a 10-frame
no-contact reference, frames with nothing pressed, frames of each catalog object pressed at forces from light
to firm, and the faults the check exists for (black, saturated, frozen, moved by 12 px). Each kind is timed
back to back (with the previous frame given, as the routine calls it) and reported as median and p99 in ms, of
wall time and of the calling thread's CPU time (with `--cv-threads 1` that is the whole cost; on a loaded,
shared machine the wall p99 is the scheduler's).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benches._timing import p99
from gripkit.clock import SimClock
from gripkit.dataset.frame_check import FrameChecker, FrameFinding, classify_frame
from gripkit.sim.catalog import load_catalog
from gripkit.sim.grip import ContactModel
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.world import World

FORCES_N = (0.1, 0.25, 0.5, 1.0, 2.0, 5.0)


def frames_of(name: str) -> tuple[np.ndarray, list[np.ndarray], list[tuple[float, np.ndarray]]]:
    """(reference, two no-contact frames, [(force N, frame)]) of one catalog object on a simulated sensor."""
    catalog = load_catalog()
    obj = catalog.get(name)
    model = ContactModel(obj, catalog.gel)
    clock = SimClock()
    world = World(obj, clock)
    opening = [obj.width_mm + 5.0]
    for agent in (1, 2):
        world.attach_opening(agent, lambda _t: opening[0])
    sensor = SimTactileSensor("SIM1-0001", world, 1, clock)
    sensor.start()
    reference = sensor.capture_reference(10)
    free = []
    for _ in range(2):
        clock.advance(0.2)
        free.append(sensor.read_latest().image)
    pressed = []
    for force in FORCES_N:
        opening[0] = obj.width_mm - model.closure_mm(force)
        world.reset()
        clock.advance(0.2)
        pressed.append((force, sensor.read_latest().image))
    sensor.close()
    return reference, free, pressed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="Timing per kind of frame.")
    parser.add_argument("--cv-threads", type=int, default=None,
                        help="cv2.setNumThreads before timing (OpenCV's default: one thread per core).")
    args = parser.parse_args()
    if args.cv_threads is not None:
        import cv2

        cv2.setNumThreads(args.cv_threads)

    names = [n for n in load_catalog().objects if n != "empty"]
    print(f"{'object':<20} " + " ".join(f"{f:>6g}N" for f in FORCES_N) + "   (first force reading CONTACT)")
    kinds: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for name in names:
        reference, (free, before), pressed = frames_of(name)
        row = [classify_frame(reference, frame) for _, frame in pressed]
        print(f"{name:<20} " + " ".join(f"{'C' if r is FrameFinding.CONTACT else r.name[:6]:>7}" for r in row))
        if name == names[0]:
            firm = pressed[-1][1]
            moved = np.roll(free, 12, axis=1)
            kinds = {
                "no contact": (reference, free, before),
                "contact": (reference, firm, free),
                "black": (reference, np.zeros_like(free), free),
                "saturated": (reference, np.full_like(free, 255), free),
                "frozen": (reference, free, free.copy()),
                "moved 12 px": (reference, moved, free),
            }
    print("\nms per frame, median / p99: wall time, and this thread's CPU time (what the check costs when the "
          "machine is not shared)")
    print(f"{'frame':<14} {'finding':<11} {'classify_frame':>20} {'cpu':>16}   {'FrameChecker.check':>20} {'cpu':>16}")
    for kind, (reference, frame, previous) in kinds.items():
        finding = classify_frame(reference, frame, previous)
        checker = FrameChecker(reference)
        row = []
        for call in (lambda r=reference, f=frame, p=previous: classify_frame(r, f, p),
                     lambda c=checker, f=frame, p=previous: c.check(f, p)):
            wall, cpu = timed_both(call, args.seconds)
            row.append(f"{statistics.median(wall):>9.3f} / {p99(wall):>7.3f} "
                       f"{statistics.median(cpu):>7.3f} / {p99(cpu):>6.3f}")
        print(f"{kind:<14} {finding.name:<11} {row[0]}   {row[1]}")


def timed_both(call, seconds: float) -> tuple[list[float], list[float]]:
    """`call` back to back for about `seconds`: each call's wall time and this thread's CPU time, in ms."""
    wall: list[float] = []
    cpu: list[float] = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        start, start_cpu = time.perf_counter(), time.thread_time()
        call()
        cpu.append((time.thread_time() - start_cpu) * 1000.0)
        wall.append((time.perf_counter() - start) * 1000.0)
    return wall, cpu


if __name__ == "__main__":
    main()
