"""How late a simulated sensor's frame may arrive, in a module that imports only the spec module (the CLI builds
and checks its `--frame-latency-ms` from it before anything loads)."""

from gripkit.params import Param

MAX_LATENCY_S = 0.4
"""Ten frames at 25 fps; within the world's record of its past steps (`gripkit.sim.world.HISTORY_S`)."""

FRAME_LATENCY_MS = Param(float, "frame_latency_ms", 0.0, "Frames reach the controller this long after exposure "
                         "(0: at once).", "ms", low=0, high=MAX_LATENCY_S * 1000.0)
"""The simulated sensors' frame latency: `gripkit evaluate`'s setting and run-controller's `--frame-latency-ms`."""
