"""What `gripkit evaluate` runs unless told otherwise, and the specs of its own settings (`plan.Settings`), in a
module that imports only the spec module (the CLI builds its options from them for `--help`)."""

import os

from gripkit.params import Param, seed

DEFAULT_OBJECTS = ("banana", "pepperoni_stick", "pringles_can", "pvc_pipe", "coffee_bean_bag")
"""The paper's five test objects, by their catalog names."""

RUNS = Param(int, "runs", 10, "Runs per object and controller (the paper: 10).", low=1, high=1000)
"""Every run's spec is built before the first runs, so the count is bounded."""
SEED = seed("Base seed: run k of an object draws the same for every controller.")
RUN_SEED = seed("The run's seed (evaluate's run of this seed draws the same object, grasp, start and sensors).")
"""One run's seed (`RunSpec.seed`), as `gripkit run-controller --sim` runs one of evaluate's runs."""

VARY_PARTS = ("object", "grasp", "start", "sensors")
"""What a run may vary: the values of `gripkit.sim.variation.VaryPart` (that module loads the catalog)."""
_SOME_PARTS = f"some of {', '.join(VARY_PARTS)} (comma-separated)"
VARY = Param(str, "vary", "all", f"What each run varies: all, none, or {_SOME_PARTS}.")
"""An evaluation varies everything, as real trials differ."""
RUN_VARY = Param(str, "vary", "none", "What the seed varies: none (the catalog's values), all (as evaluate's runs), "
                 f"or {_SOME_PARTS}.")
"""One run varies nothing unless asked: the catalog's object as written."""
JOBS = Param(int, "jobs", os.cpu_count() or 1, "Runs in parallel: worker processes, by default one per core of "
             "this machine.", low=1, high=256)
