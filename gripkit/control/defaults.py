"""The controllers' kinds and the closed loop's defaults, in a module that imports only the kernel: the CLI shows
them in `--help` without loading the loop (onnxruntime, OSQP)."""

from __future__ import annotations

from enum import StrEnum

from ..errors import UsageError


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
    def parse(cls, text: str, what: str = "--controller") -> ControllerKind:
        """The kind a command-line word names; anything else is refused in one line naming `what`."""
        try:
            return cls(text.strip())
        except ValueError:
            raise UsageError(f"{what} {text!r} is not one of {', '.join(CONTROLLERS)}") from None


LEARNED = (ControllerKind.TWO_AGENT, ControllerKind.SINGLE)
"""The learned MPCs: they need a weights file."""
BASELINES = (ControllerKind.PD, ControllerKind.MODEL_MPC)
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
