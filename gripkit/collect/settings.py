"""What a collection records unless told otherwise: how many trials and the jitter's seed, as specs in a module
that imports only the spec module (`collect.session` loads numpy; the CLI builds `collect --trials` and `--seed`
from these for `--help`)."""

from gripkit.params import Param, seed

TRIALS = Param(int, "trials", 1, "Trials to record and keep in this run (resuming a dataset: this many more). On a "
               "real rig at a terminal you keep, discard (marked so, never deleted) or redo each one, and q stops "
               "between trials: a discarded or redone trial does not count.", low=1, high=10_000)
"""Bounded so that a typo (an extra zero or three) cannot start a collection that runs for days."""
SEED = seed("Seed of the width jitter (default: random, recorded).", default=None)
"""None: `collect.session` draws one and records it in the dataset, so the jitter can be reproduced."""
