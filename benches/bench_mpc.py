"""Reproduce the paper's runtime table (Table IV) for the tactile MPC on this machine, plus bounded planning
and the encoder. Prints markdown tables ready to paste into the README.

    .venv/bin/python benches/bench_mpc.py [--calls 2000] [--blas-threads N]

Two-agent and single-agent plans are timed side by side in one process (interleaved rounds, each call
timed on its own), so the ratio is not skewed by the machine's load drifting between the two.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

# BLAS threads must be chosen before numpy loads; tiny products are slower with thread hand-offs.
if "--blas-threads" in sys.argv:
    os.environ["OPENBLAS_NUM_THREADS"] = sys.argv[sys.argv.index("--blas-threads") + 1]

import numpy as np

from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.encoder import TactileEncoder
from gripkit.control.mpc.controller import TactileMPC
from gripkit.control.mpc.qp import CLOSED_FORM
from gripkit.drivers.base import GripperLimits

BATCHES = (1, 2, 4, 8, 16, 32, 64, 128)
PAPER_S = {  # Table IV, forward runtime in seconds on their machine (PyTorch)
    "two-agent": (0.0252, 0.0127, 0.0196, 0.0362, 0.0684, 0.169, 0.331, 0.691),
    "single": (0.0107, 0.0122, 0.0161, 0.0257, 0.0514, 0.113, 0.235, 0.481),
}


def stats_us(samples: list[float]) -> tuple[float, float]:
    arr = np.asarray(samples) * 1e6
    return float(np.median(arr)), float(np.percentile(arr, 99))


def bench_unbounded(calls: int) -> list[tuple[int, tuple[float, float], tuple[float, float]]]:
    mpcs = {kind: TactileMPC(init_weights(kind)) for kind in ("single", "two-agent")}
    rng = np.random.default_rng(0)
    rows = []
    rounds, per_round = 20, max(1, calls // 20)
    for batch in BATCHES:
        inputs = {}
        for kind, mpc in mpcs.items():
            shape = (mpc.agents,) if batch == 1 else (batch, mpc.agents)
            inputs[kind] = (
                rng.normal(0, 1, (*shape, mpc.embedding_size)),
                rng.uniform(20, 60, shape),
                rng.normal(0, 2, shape),
            )
        times: dict[str, list[float]] = {kind: [] for kind in mpcs}
        for kind, mpc in mpcs.items():  # warm up
            for _ in range(50):
                mpc.plan(*inputs[kind])
        for _ in range(rounds):
            for kind, mpc in mpcs.items():
                f, p, v = inputs[kind]
                plan, clock, out = mpc.plan, time.perf_counter, times[kind]
                for _ in range(per_round):
                    t0 = clock()
                    plan(f, p, v)
                    out.append(clock() - t0)
        rows.append((batch, stats_us(times["two-agent"]), stats_us(times["single"])))
    return rows


SCENARIOS = {
    # a Robotiq 2F-85's own limits: bounds rarely bind (the weights' v_max 20 mm/s, 0..85 mm)
    "rig limits": [GripperLimits(0.0, 85.0, 150.0, 50.0), GripperLimits(0.0, 85.0, 150.0, 50.0)],
    # stress: a 3 mm/s speed limit binds while approaching, agent 1's safe minimum binds before its target
    "binding": [GripperLimits(39.8, 85.0, 3.0, 50.0), GripperLimits(10.0, 85.0, 3.0, 50.0)],
}


def bench_bounded(kind: str, scenario: str, ticks: int) -> dict[str, tuple[float, float, float, int]]:
    """The demo bundle in closed loop on a toy plant whose contact level rises 1.4 per mm once touching.

    Per path: wall-clock median and p99, and the p99 of the thread's CPU time (what the plan itself costs,
    without the preemptions of a shared machine)."""
    mpc = TactileMPC(init_weights(kind))
    na = mpc.agents
    mpc.apply_gripper_limits(SCENARIOS[scenario][:na])
    wall: dict[str, list[float]] = {"all": [], "closed-form": [], "osqp": []}
    cpu: dict[str, list[float]] = {key: [] for key in wall}
    for episode in range(max(1, ticks // 200)):
        p, v = np.array([50.0, 52.0])[:na] + episode % 3, np.zeros(na)
        touch = np.array([40.0, 42.0])[:na]
        for _ in range(200):
            f = np.zeros((na, mpc.embedding_size))
            f[:, 0] = 1.4 * np.maximum(0.0, touch - p) - 1.0
            t0, c0 = time.perf_counter(), time.thread_time()
            command = mpc.plan(f, p, v, bounded=True)[:, 0]
            elapsed, used = time.perf_counter() - t0, time.thread_time() - c0
            path = "closed-form" if mpc.last_paths[0] == CLOSED_FORM else "osqp"
            for key in ("all", path):
                wall[key].append(elapsed)
                cpu[key].append(used)
            v, p = (command - p) / mpc.dt, command
    return {key: (*stats_us(wall[key]), stats_us(cpu[key])[1], len(wall[key])) for key in wall if wall[key]}


def bench_encoder(calls: int, threads: int) -> tuple[float, float]:
    encoder = TactileEncoder.from_bundle(init_weights("two-agent"), threads=threads)
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(2)]
    for _ in range(20):
        encoder.encode(frames)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        encoder.encode(frames)
        times.append(time.perf_counter() - t0)
    return stats_us(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="Timed calls per batch size and controller.")
    parser.add_argument("--blas-threads", type=int, default=None, help="Set OPENBLAS_NUM_THREADS (default: leave).")
    args = parser.parse_args()
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"# gripkit MPC runtime (numpy {np.__version__}, OPENBLAS_NUM_THREADS={blas}, {os.cpu_count()} CPUs)\n")

    print("## Unconstrained plan (closed form), time per call: two-agent vs single-agent (paper Table IV)\n")
    print("| batch | two-agent median µs | p99 µs | single median µs | p99 µs | ratio | paper two-agent ms |"
          " paper single ms | paper ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i, (batch, (two_med, two_p99), (one_med, one_p99)) in enumerate(bench_unbounded(args.calls)):
        paper_two, paper_one = PAPER_S["two-agent"][i], PAPER_S["single"][i]
        print(
            f"| {batch} | {two_med:.1f} | {two_p99:.1f} | {one_med:.1f} | {one_p99:.1f} | {two_med / one_med:.2f} |"
            f" {paper_two * 1e3:.1f} | {paper_one * 1e3:.1f} | {paper_two / paper_one:.2f} |"
        )

    print("\n## Bounded plan (closed form unless a bound binds, then OSQP, warm-started), 5 closed-loop runs\n")
    print("| controller | bounds | path | calls | median µs | p99 µs | p99 CPU µs |")
    print("|---|---|---|---|---|---|---|")
    for scenario in SCENARIOS:
        for kind in ("two-agent", "single"):
            for path, (med, p99, cpu_p99, count) in bench_bounded(kind, scenario, 1000).items():
                print(f"| {kind} | {scenario} | {path} | {count} | {med:.1f} | {p99:.1f} | {cpu_p99:.1f} |")

    print("\n## Encoder (demo ONNX encoder of `gripkit weights init`): one batched call, two 320×240 frames\n")
    print("| intra-op threads | median µs | p99 µs |")
    print("|---|---|---|")
    for threads in (1, 2):
        med, p99 = bench_encoder(200, threads)
        print(f"| {threads} | {med:.0f} | {p99:.0f} |")
    print("\nPaper columns: Table IV, the forward pass in PyTorch on their machine (per batch, in ms).")
    print("A trained ResNet-152 encoder costs far more than this demo encoder (~0.16 s per frame in their code).")


if __name__ == "__main__":
    main()
