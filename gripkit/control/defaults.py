"""The controllers' kinds and the closed loop's parameters (their specs: `gripkit.params`), in a module that
imports only the kernel: the CLI builds its options from them without loading the loop (onnxruntime, OSQP)."""

from __future__ import annotations

from enum import StrEnum

from gripkit.errors import UsageError
from gripkit.params import Param, seed


class ControllerKind(StrEnum):
    """Which controller runs; its value is the name the command line and the logs use."""

    TWO_AGENT = "two-agent"
    """The paper's learned two-agent MPC (needs two-agent weights)."""
    SINGLE = "single"
    """LeTac-MPC's learned single-agent MPC, one per gripper (needs single weights)."""
    PD = "pd"
    """The contact-area PD baseline."""
    MODEL_MPC = "model-mpc"
    """The contact-area model-based MPC baseline."""

    @property
    def learned(self) -> bool:
        """Whether it runs a weights bundle (and so needs one)."""
        return self in LEARNED

    @classmethod
    def parse(cls, text: str, what: str = "controller kind") -> ControllerKind:
        """The kind a word names (the value the command line and the logs use); anything else is refused in one
        line naming `what` (the command passes its flag)."""
        try:
            return cls(text.strip())
        except ValueError:
            raise UsageError(f"{what} {text!r} is not one of {', '.join(CONTROLLERS)}") from None


LEARNED = (ControllerKind.TWO_AGENT, ControllerKind.SINGLE)
"""The learned MPCs: they need a weights file."""
BASELINES = (ControllerKind.PD, ControllerKind.MODEL_MPC)
"""The contact-area baselines (`gripkit.control.baselines`)."""
CONTROLLERS = (*LEARNED, *BASELINES)

CONTROLLER = Param(str, "controller", ControllerKind.TWO_AGENT.value, "Which controller grasps: two-agent and single "
                   "are the learned MPCs (they run weights), pd and model-mpc the contact-area baselines.",
                   choices=tuple(kind.value for kind in CONTROLLERS))
"""The paper's controller unless told; `ControllerKind.parse` reads the word (and refuses another)."""
WEIGHTS_KIND = Param(str, "kind", help="The learned controller the weights are for.",
                     choices=tuple(kind.value for kind in LEARNED))

DEFAULT_HOLD_S = 15.0
"""The paper's success criterion holds the grasp for 15 s."""
DEFAULT_GRASP_TIMEOUT_S = 30.0
BASELINE_RATE_HZ = 25.0
"""The contact-area baselines' default rate: the GelSight Mini's frame rate (LeTac ran its camera-bound
loops at 25-60 Hz; faster than the sensor only re-reads the same frame)."""
DEFAULT_APPROACH_SPEED_MM_S = 20.0
"""The 2F-85's slowest speed (a 2F-140 is raised to its own 30 mm/s): 0.8 mm per approach tick at 25 Hz."""
MAX_WAIT_S = 600.0
"""A wait for activation, motion or a grasp: at most ten minutes (a longer one never ends in a test)."""
MAX_HOLD_S = 24 * 3600.0
"""A hold may be an endurance test: up to a day."""

HOLD = Param(float, "duration_s", DEFAULT_HOLD_S, "How long the stable grasp is held (for a success).", "s", low=0,
             high=MAX_HOLD_S, low_open=True)
GRASP_TIMEOUT = Param(float, "grasp_timeout_s", DEFAULT_GRASP_TIMEOUT_S, "No stable grasp by then (after the "
                      "hand-over) ends the run.", "s", low=0, high=MAX_WAIT_S, low_open=True)
APPROACH_SPEED = Param(float, "approach_speed_mm_s", DEFAULT_APPROACH_SPEED_MM_S, "Close at this speed (within the "
                       "grippers' limits) until each first touches, then hand over to the controller; 0: no approach.",
                       "mm/s", low=0)
LOOP_RATE = Param(float, "rate_hz", None, "Loop rate (default: the controller's own, 1/dt; the baselines' 25 Hz).",
                  "Hz", low=1, high=60, optional=True)
"""A loop reading GelSight frames (25 fps on a Mini): LeTac-MPC ran its camera-bound loops at 25-60 Hz."""

DEMO_SEED = seed("Seed of the encoder's random (unused by the cost) features.")
"""The demo weights' seed (`gripkit.control.bundle.demo_weights.init_weights`): `weights init` builds its option
from it without loading the bundle (numpy, onnx)."""
