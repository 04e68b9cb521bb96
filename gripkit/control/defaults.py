"""The controllers' names and the closed loop's defaults, in a module that imports nothing: the CLI shows them
in `--help` without loading the loop (onnxruntime, OSQP)."""

LEARNED = ("two-agent", "single")
"""The learned MPCs: they need a weights file."""
BASELINES = ("pd", "model-mpc")
"""The contact-area baselines (`gripkit.control.baselines`)."""
CONTROLLERS = (*LEARNED, *BASELINES)

DEFAULT_HOLD_S = 15.0
"""The paper's success criterion holds the grasp for 15 s."""
DEFAULT_GRASP_TIMEOUT_S = 30.0
BASELINE_RATE_HZ = 25.0
"""The contact-area baselines' default rate: the GelSight Mini's frame rate (LeTac ran its camera-bound
loops at 25-60 Hz; faster than the sensor only re-reads the same frame)."""
DEFAULT_APPROACH_SPEED_MM_S = 20.0
"""The 2F-85's slowest speed (a 2F-140 is raised to its own 30 mm/s): 0.8 mm per approach tick at 25 Hz."""
