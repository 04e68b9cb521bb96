"""The paper's Table III on the simulated rig, timed: what `gripkit evaluate --sim` runs, through its package.

    .venv/bin/python benches/bench_table3.py [--runs 10] [--jobs 2] [--hold 15] [--vary all] [--seed 0]

Five test objects × four controllers (the learned ones with the untrained `gripkit weights init` demo bundles)
× N runs, each on its own simulated rig in a worker process, judged by the world's ground truth
(`gripkit.evaluate.judge`). Prints the markdown tables, then the wall time: the target is 5 × 4 × 10 runs in
at most 15 minutes with --jobs 2 on the 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gripkit.control.defaults import CONTROLLERS
from gripkit.control.loop import DEFAULT_GRASP_TIMEOUT_S, DEFAULT_HOLD_S
from gripkit.evaluate.defaults import DEFAULT_OBJECTS, RUNS, SEED, VARY
from gripkit.evaluate.plan import Settings, make_specs
from gripkit.evaluate.pool import run_all
from gripkit.evaluate.table import Summary, markdown
from gripkit.sim.variation import parse_vary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=RUNS.default, help=f"{RUNS.help} ({RUNS.default})")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    parser.add_argument("--hold", type=float, default=DEFAULT_HOLD_S, help="hold, s (15, the paper's)")
    parser.add_argument("--grasp-timeout", type=float, default=DEFAULT_GRASP_TIMEOUT_S)
    parser.add_argument("--vary", default=VARY.default, help=VARY.help)
    parser.add_argument("--seed", type=int, default=SEED.default, help=SEED.help)
    args = parser.parse_args()
    settings = Settings(objects=DEFAULT_OBJECTS, controllers=CONTROLLERS, runs=args.runs, seed=args.seed,
                        parts=parse_vary(args.vary), hold_s=args.hold, grasp_timeout_s=args.grasp_timeout,
                        jobs=args.jobs, weights={"two-agent": None, "single": None})
    specs = make_specs(settings)
    print(f"{len(specs)} runs, {args.jobs} processes; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    wall = time.perf_counter()
    batch = run_all(specs, jobs=args.jobs)
    elapsed = time.perf_counter() - wall
    print(markdown(Summary(batch.results, settings.objects, settings.controllers), settings.describe()))
    per_run = [r.wall_s for r in batch.results]
    print(f"wall {elapsed:.0f} s for {len(batch.results)} runs ({elapsed / 60:.1f} min); per run median "
          f"{statistics.median(per_run):.1f} s, longest {max(per_run):.1f} s; load average now "
          f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
