"""What `gripkit evaluate` runs unless told otherwise, and the specs of its own settings (`plan.Settings`), in a
module that imports only the spec module (the CLI builds its options from them for `--help`)."""

import os

from gripkit.params import Param

DEFAULT_OBJECTS = ("banana", "pepperoni_stick", "pringles_can", "pvc_pipe", "coffee_bean_bag")
"""The paper's five test objects, by their catalog names."""

RUNS = Param(int, "runs", 10, "Runs per object and controller (the paper: 10).", low=1, high=1000)
"""Every run's spec is built before the first runs, so the count is bounded."""
SEED = Param(int, "seed", 0, "Base seed: run k of an object draws the same for every controller.", low=0,
             high=2**32 - 1)
"""numpy's seeds: non-negative and 32-bit."""
JOBS = Param(int, "jobs", os.cpu_count() or 1, "Runs in parallel: worker processes, by default one per core of "
             "this machine.", low=1, high=256)
