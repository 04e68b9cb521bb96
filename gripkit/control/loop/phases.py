"""The run's vocabulary: the phases it goes through, the ways it can end, and the error it stops with."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from gripkit.guard import ActivityStopped


class Phase(StrEnum):
    """Where the run is; the value is what the tick log and error lines say."""

    START = "start"
    """Opening to the start width and taking the no-contact references."""
    APPROACH = "approach"
    """Closing at the approach speed until each gripper first touches."""
    GRASP = "grasp"
    """The controller closes until the grasp is stable."""
    HOLD = "hold"
    """The controller keeps the stable grasp for the hold time."""


class Outcome(StrEnum):
    """How a run that did not fault ended, before the ground truth is consulted (`Ending` says it in words)."""

    HELD = "held"
    """The grasp was held for the whole hold time; its text is exactly this value."""
    NO_STABLE_GRASP = "no stable grasp"
    GRASP_LOST = "grasp lost"
    APPROACH_SAFE_MINIMUM = "approach reached the safe minimum"
    APPROACH_TIMED_OUT = "approach timed out"


@dataclass(frozen=True)
class Ending:
    """An outcome and the line that reports it (the result's and the log's `outcome` string)."""

    outcome: Outcome
    text: str

    @classmethod
    def held(cls) -> Ending:
        return cls(Outcome.HELD, Outcome.HELD.value)

    @classmethod
    def no_stable_grasp(cls, timeout_s: float) -> Ending:
        return cls(Outcome.NO_STABLE_GRASP, f"no stable grasp within {timeout_s:g} s")

    @classmethod
    def grasp_lost(cls, agent: int, held_s: float) -> Ending:
        return cls(Outcome.GRASP_LOST, f"grasp lost: agent {agent} out of contact after {held_s:.2f} s of hold")

    @classmethod
    def approach_safe_minimum(cls, gripper_names: list[str], minimum_mm: float) -> Ending:
        who = " and ".join(gripper_names)
        text = f"approach: {who} reached the safe minimum {minimum_mm:g} mm without touching"
        return cls(Outcome.APPROACH_SAFE_MINIMUM, text)

    @classmethod
    def approach_timed_out(cls, timeout_s: float, untouched: list[str]) -> Ending:
        text = f"approach: no first contact within {timeout_s:.3g} s ({', '.join(untouched)})"
        return cls(Outcome.APPROACH_TIMED_OUT, text)


class ControlLoopError(ActivityStopped):
    """The loop stopped on a fault (at `tick`) and put the grippers in the safe state; keeps the cause's exit
    code. Also what the loop's own checks raise inside it (the watchdog)."""

    def __init__(self, message: str, *, cause: BaseException | None = None, tick: int | None = None) -> None:
        super().__init__(message, cause=cause)
        self.tick = tick
