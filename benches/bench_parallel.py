"""Both grippers' commands of a tick in series vs at once, on the emulated grippers side by side.

    .venv/bin/python benches/bench_parallel.py [--seconds S] [--loop-seconds S]

Two measurements, each serial then parallel (`BothGrippers(parallel=False/True)`):
1. the command part alone: one tick's two `move()` calls (two FC23 exchanges, the real driver over TCP to the
   two emulated Robotiq slaves of the simulated rig) back to back for `--seconds`, on the link as it is (the
   emulators answer at once) and with 2.6 ms of emulated wire time per exchange (an FC23 round trip at 115200
   baud: 19 + 11 bytes), which is what the exchanges cost on RS-485;
2. the whole closed loop (`run_closed_loop`, 25 Hz, real time, wood block, the `weights init` two-agent
   controller with a fixed embedding in place of the encoder) for `--loop-seconds` of hold: the tick log's
   command part and tick total.
Figures are wall-clock ms (perf_counter), median / p99; the machine's load average is printed with them.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import p99, timed
from bench_loop import FixedEmbedding

from gripkit.clock import RealClock
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.factory import make_controller
from gripkit.control.learned import LearnedMPCController
from gripkit.control.loop import LoopSettings, run_closed_loop
from gripkit.control.loop.pair import BothGrippers
from gripkit.sim.rig import build_sim_rig

WIRE_S = 0.0026
"""An FC23 round trip on RS-485 at 115200 baud 8N1: 30 characters of 86.8 us."""


def commands(parallel: bool, seconds: float, wire_s: float) -> list[float]:
    rig = build_sim_rig("empty", clock=RealClock())
    try:
        for emulator in rig.simulation.emulators:
            emulator.delay_replies(wire_s)
        grippers = rig.grippers
        targets = iter(range(10**9))

        def tick() -> None:
            opening = 40.0 + next(targets) % 2  # alternate, so every command is a new target
            both.run([lambda g=g: g.move(opening, speed_mm_s=50.0) for g in grippers])

        with BothGrippers(parallel) as both:
            timed(tick, 0.5)  # warm up: the worker thread, the sockets
            return timed(tick, seconds)
    finally:
        rig.close()


def loop(parallel: bool, seconds: float) -> tuple[list[float], list[float], int]:
    rig = build_sim_rig("wood_block", clock=RealClock(), seed=1)
    try:
        bundle = replace(init_weights("two-agent"), dt=0.04)
        controller = make_controller(ControllerKind.TWO_AGENT, weights=bundle, limits=[g.limits for g in rig.grippers])
        assert isinstance(controller, LearnedMPCController)
        controller.encoder = FixedEmbedding(2, bundle.embedding_size)
        records = []
        result = run_closed_loop(
            rig, controller,
            LoopSettings(duration_s=seconds, start_width_mm=42.0, grasp_timeout_s=seconds, overrun_margin_s=math.inf),
            on_tick=records.append, parallel_commands=parallel,
        )
    finally:
        rig.close()
    ticks = [r for r in records if r.phase.value != "approach"]
    return [r.latency_ms["command"] for r in ticks], [r.latency_ms["total"] for r in ticks], result.missed_ticks


def cell(samples: list[float]) -> str:
    return f"{statistics.median(samples):.2f} / {p99(samples):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="Per command measurement (default 10).")
    parser.add_argument("--loop-seconds", type=float, default=20.0, help="Hold per loop run (default 20).")
    args = parser.parse_args()
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    print("\n| measured | link | serial (ms, median / p99) | parallel (ms, median / p99) | samples |")
    print("|---|---|---|---|---|")
    for wire_s, link in ((0.0, "emulator, no wire time"), (WIRE_S, "emulator + 2.6 ms wire time each")):
        serial, parallel = commands(False, args.seconds, wire_s), commands(True, args.seconds, wire_s)
        print(f"| two moves (2x FC23) | {link} | {cell(serial)} | {cell(parallel)} | {len(serial)} / {len(parallel)} |")
    (serial_cmd, serial_total, serial_missed), (par_cmd, par_total, par_missed) = (
        loop(False, args.loop_seconds), loop(True, args.loop_seconds)
    )
    print(f"| loop at 25 Hz: command | emulator | {cell(serial_cmd)} | {cell(par_cmd)} | "
          f"{len(serial_cmd)} / {len(par_cmd)} |")
    print(f"| loop at 25 Hz: tick total | emulator | {cell(serial_total)} | {cell(par_total)} | "
          f"missed {serial_missed} / {par_missed} |")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
