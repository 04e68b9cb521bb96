"""How fast synthetic GelSight Mini frames render, and how fast the simulated world + sensor steps.

    .venv/bin/python benches/bench_tactile.py [--seconds S]

Prints median and p99 per frame for one 320x240 sensor (all effects on, and clean), on one core
(OpenCV limited to one thread), for a block face, a cylinder line contact and a bag; then the rate of
world + sensor steps (advance the sim clock one frame period, `read_next`, render from `world.state`).
Target: >= 200 frames/s (median <= 5 ms) for one sensor with all effects.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
from _timing import p99, timed

from gripkit.clock import SimClock
from gripkit.sim.catalog import ObjectSpec, get_object
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.tactile import RenderEffects, TactileRenderer
from gripkit.sim.world import ContactState, World


def report(label: str, samples: list[float]) -> None:
    median = statistics.median(samples)
    rate = 1000 / median
    print(f"{label:44s} median {median:6.2f} ms  p99 {p99(samples):6.2f} ms  ({rate:6.0f} /s, n={len(samples)})")


def frames(renderer: TactileRenderer, contact: ContactState, obj: ObjectSpec | None) -> Callable[[], object]:
    """One render call per call, with a fresh frame index each time (new noise offset)."""
    counter = iter(range(10**9))
    return lambda: renderer.render(contact, obj, next(counter))


def held_world(name: str, closure_mm: float) -> tuple[World, SimClock]:
    obj = get_object(name)
    clock = SimClock()
    world = World(obj, clock)
    for agent in (1, 2):
        world.attach_opening(agent, lambda _t: obj.width_mm - closure_mm)
    return world, clock


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.6, help="time per measurement")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    for name in ("hard_rubber_block", "pvc_pipe", "coffee_bean_bag"):
        world, _ = held_world(name, 1.2)
        contact, obj = world.state(0.5).agent(1), world.object
        for label, effects in (("all effects", RenderEffects()), ("clean", RenderEffects.none())):
            renderer = TactileRenderer("SIM1-0001", effects=effects)
            renderer.render(contact, obj, 0)  # bag textures are built on first use
            report(f"render {name} ({label})", timed(frames(renderer, contact, obj), args.seconds))
    world, clock = held_world("hard_rubber_block", 1.2)
    obj = world.object
    assert obj is not None
    world.attach_opening(1, lambda t: obj.width_mm - 1.2 + 0.05 * (t % 10))  # slowly opening and re-closing
    sensor = SimTactileSensor("SIM1-0001", world, 1, clock)
    sensor.start()
    last = [sensor.read_latest().counter]

    def step() -> None:
        clock.advance(1 / sensor.fps)
        last[0] = sensor.read_next(last[0]).counter

    report("world + sensor step (one 40 ms frame period)", timed(step, args.seconds))

    def physics() -> None:
        clock.advance(0.002)
        world.state()

    report("world step alone (2 ms of physics)", timed(physics, args.seconds))


if __name__ == "__main__":
    main()
