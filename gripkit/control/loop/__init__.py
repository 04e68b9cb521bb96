"""The closed loop on the rig: read both sensors, encode, plan and command each gripper at the controller's rate.

A run goes through the phases start, approach (unless the approach speed is 0), grasp and hold; `run.py` runs
them, each on the one tick skeleton of `schedule.py`. Everything callers use is importable from here.
"""

from gripkit.control.loop.approach import (
    APPROACH_LEAD_PERIODS,
    APPROACH_RATE_HZ,
    APPROACH_TIMEOUT_MARGIN_S,
    ApproachReport,
)
from gripkit.control.loop.judge import GraspCriteria, TactileContact
from gripkit.control.loop.moves import clamp_command_mm
from gripkit.control.loop.phases import ControlLoopError, Ending, Outcome, Phase
from gripkit.control.loop.result import LatencyStats, LoopResult
from gripkit.control.loop.run import ClosedLoop, run_closed_loop
from gripkit.control.loop.schedule import PARTS
from gripkit.control.loop.settings import (
    BASELINE_RATE_HZ,
    DEFAULT_APPROACH_SPEED_MM_S,
    DEFAULT_GRASP_TIMEOUT_S,
    DEFAULT_HOLD_S,
    FRAME_TIMEOUT_S,
    LoopSettings,
)
from gripkit.control.loop.start import REFERENCE_FRAMES, START_TIMEOUT_MARGIN_S
from gripkit.control.loop.step import ControllerFactory
from gripkit.control.loop.ticklog import TickRecord
from gripkit.control.loop.truth import AgentTruth, GroundTruth, GroundTruthReport, WorldTruth

__all__ = [
    "APPROACH_LEAD_PERIODS",
    "APPROACH_RATE_HZ",
    "APPROACH_TIMEOUT_MARGIN_S",
    "BASELINE_RATE_HZ",
    "DEFAULT_APPROACH_SPEED_MM_S",
    "DEFAULT_GRASP_TIMEOUT_S",
    "DEFAULT_HOLD_S",
    "FRAME_TIMEOUT_S",
    "PARTS",
    "REFERENCE_FRAMES",
    "START_TIMEOUT_MARGIN_S",
    "AgentTruth",
    "ApproachReport",
    "ClosedLoop",
    "ControlLoopError",
    "ControllerFactory",
    "Ending",
    "GraspCriteria",
    "GroundTruth",
    "GroundTruthReport",
    "LatencyStats",
    "LoopResult",
    "LoopSettings",
    "Outcome",
    "Phase",
    "TactileContact",
    "TickRecord",
    "WorldTruth",
    "clamp_command_mm",
    "run_closed_loop",
]
