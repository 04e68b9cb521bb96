"""Per-tick latency and missed ticks of the whole closed loop on the simulated rig, in real time.

    .venv/bin/python benches/bench_loop.py [--duration S] [--rates 10 25]

For each rate (10 Hz: the paper's dt = 0.1 s; 25 Hz: LeTac's) the two-agent `weights init` controller runs
`run_closed_loop` on the simulated rig on the wall clock (grippers: the real driver over TCP to emulated
Robotiq slaves in this process; sensors rendered on demand), grasping the wood block and holding it for
`--duration` seconds, twice: with the bundle's ONNX encoder, and with the encoder replaced by a fixed
(zero) embedding, which leaves the read, the MPC plan and the two FC23 exchanges. The watchdog's overrun
margin is off so that every missed tick is counted instead of stopping the run.

Figures per tick (wall clock, perf_counter): read (both sensors' latest frames; in the simulation this
RENDERS both frames on demand, on hardware the reader thread has decoded them already), encode, plan,
command (both FC23 exchanges), control = encode + plan + command (frames in hand -> both commands sent),
and the whole tick (read, control, then contact monitoring). A tick is missed when it ends after its period.
Targets (issue 5): tick latency without the encoder <= 2 ms p99; no tick missed at 10 Hz and at 25 Hz over
60 s.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from gripkit.clock import RealClock
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.factory import make_controller
from gripkit.control.learned import LearnedMPCController
from gripkit.control.loop import LatencyStats, LoopSettings, run_closed_loop
from gripkit.sim.rig import build_sim_rig

OBJECT = "wood_block"
START_MM = 42.0


class FixedEmbedding:
    """Stands in for the encoder: the same (zero) embedding every tick, at no cost."""

    def __init__(self, agents: int, embedding_size: int) -> None:
        self.embedding_size = embedding_size
        self._embedding = np.zeros((agents, embedding_size))

    def encode(self, images: object) -> np.ndarray:
        return self._embedding


@dataclass
class Row:
    rate_hz: float
    encoder: bool
    ticks: int
    missed: int
    achieved_hz: float
    read: LatencyStats
    encode: LatencyStats
    plan: LatencyStats
    command: LatencyStats
    control: LatencyStats
    total: LatencyStats
    outcome: str


def run(rate_hz: float, with_encoder: bool, duration_s: float) -> Row:
    rig = build_sim_rig(OBJECT, clock=RealClock(), seed=1)  # the wall clock: ticks take their real time
    try:
        bundle = replace(init_weights("two-agent"), dt=1.0 / rate_hz)
        controller = make_controller(ControllerKind.TWO_AGENT, weights=bundle, limits=[g.limits for g in rig.grippers])
        assert isinstance(controller, LearnedMPCController)
        if not with_encoder:
            controller.encoder = FixedEmbedding(2, bundle.embedding_size)
        result = run_closed_loop(
            rig, controller,
            LoopSettings(duration_s=duration_s, start_width_mm=START_MM, grasp_timeout_s=duration_s,
                         overrun_margin_s=math.inf),
        )
    finally:
        rig.close()
    part = result.latency
    return Row(
        rate_hz=rate_hz, encoder=with_encoder, ticks=result.ticks, missed=result.missed_ticks,
        achieved_hz=result.achieved_rate_hz, read=part["read"], encode=part["encode"], plan=part["plan"],
        command=part["command"], control=part["control"], total=part["total"],
        outcome=result.outcome,
    )


def cell(stats: LatencyStats) -> str:
    return f"{stats.median_ms:.2f} / {stats.p99_ms:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="Hold (s) per configuration (default 60).")
    parser.add_argument("--rates", type=float, nargs="+", default=[10.0, 25.0], help="Loop rates in Hz.")
    args = parser.parse_args()
    print(f"simulated rig in real time, {OBJECT}, hold {args.duration:g} s per row; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    rows = [run(rate, encoder, args.duration) for rate in args.rates for encoder in (True, False)]
    print()
    print("| rate | encoder | ticks | missed | achieved | read (sim render) | encode | plan | command (2× FC23) "
          "| control | tick total |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r.rate_hz:g} Hz | {'ONNX demo' if r.encoder else 'none (fixed)'} | {r.ticks} | {r.missed} "
            f"| {r.achieved_hz:.2f} Hz | {cell(r.read)} | {cell(r.encode)} | {cell(r.plan)} | {cell(r.command)} "
            f"| {cell(r.control)} | {cell(r.total)} |"
        )
    print("\nms, median / p99 per tick; control = encode + plan + command. Targets: tick latency without the encoder "
          "<= 2 ms p99 (the control column of the 'none' rows); no missed tick at 10 and 25 Hz over 60 s.")
    for r in rows:
        print(f"  {r.rate_hz:g} Hz, encoder {'on' if r.encoder else 'off'}: {r.outcome}")


if __name__ == "__main__":
    main()
