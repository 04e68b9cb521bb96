"""How late a simulated sensor's frame may arrive, in a module that imports nothing (the CLI checks its option
against it before anything loads)."""

MAX_LATENCY_S = 0.4
"""Ten frames at 25 fps; within the world's record of its past steps (`gripkit.sim.world.HISTORY_S`)."""
