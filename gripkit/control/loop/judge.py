"""The grasp judge: what counts as contact and a stable grasp, when the hold begins and ends, and the verdict.

It judges from what the rig reports (gOBJ, the tactile contact area, measured openings); the simulator's ground
truth only enters the verdict, never the control.
"""

from __future__ import annotations

import statistics
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from gripkit.control.contact_area import ContactArea
from gripkit.control.loop.phases import Ending, Outcome, Phase
from gripkit.control.loop.truth import GroundTruthReport
from gripkit.drivers.base import GripperStatus, ObjectState
from gripkit.errors import UsageError


@dataclass(frozen=True)
class GraspCriteria:
    """What counts as in contact, a stable grasp and slip.

    Stable grasp: both grippers in contact (gOBJ reports contact, or the contact area is at least
    `contact_min_px`) at every tick of the last `steady_window_s`, over which each measured opening moved by at
    most `steady_tolerance_mm`. The grasp is lost in the hold if a gripper is out of contact for a whole window.
    """

    contact_min_px: int = 300
    """Contact area (Mini pixels at 320x240, ~0.004 mm² each) that counts as touching: ~1.2 mm²."""
    approach_contact_px: int = 100
    """Contact area that ends a gripper's approach (first touch, ~0.4 mm²): the 7x7 opening of the contact mask
    leaves no specks of noise, so a smaller area than `contact_min_px` stops the fingers sooner."""
    steady_window_s: float = 0.5
    steady_tolerance_mm: float = 1.0
    """Largest change of a measured opening over the window (a Robotiq count is 0.37 mm on a 2F-85)."""
    no_slip_mm: float = 0.5
    """Slip during the hold below this is not slip (the paper judged slip by eye)."""

    def __post_init__(self) -> None:
        if min(self.contact_min_px, self.approach_contact_px) < 1:
            raise UsageError(f"grasp criteria need contact areas of at least 1 px, got {self}")
        if not self.steady_window_s > 0 or not self.steady_tolerance_mm > 0:
            raise UsageError(f"grasp criteria need a positive window and tolerance, got {self}")
        if not self.no_slip_mm > 0:
            raise UsageError(f"grasp criteria need no_slip_mm > 0, got {self.no_slip_mm}")


TactileContact = ContactArea
"""The loop watches contact with the baselines' own contact area (per sensor against its no-contact reference,
uint8, each reference blurred once: ~0.4 ms a frame), so its contact and the baselines' c are the same pixels."""


def reports_contact(status: GripperStatus) -> bool:
    """The gripper's own object detection (gOBJ) says its fingers stopped on something."""
    return status.object in (ObjectState.CONTACT_CLOSING, ObjectState.CONTACT_OPENING)


class GraspWatch:
    """Decides when the grasp is stable and when it is lost, from contact and measured openings only."""

    def __init__(self, criteria: GraspCriteria) -> None:
        self.criteria = criteria
        self._window: deque[tuple[float, bool, float, float]] = deque()
        self._out_of_contact_since: list[float | None] = [None, None]

    def stable(self, now_s: float, contact: Sequence[bool], openings_mm: Sequence[float]) -> bool:
        window = self._window
        window.append((now_s, all(contact), openings_mm[0], openings_mm[1]))
        while len(window) > 1 and window[1][0] <= now_s - self.criteria.steady_window_s:
            window.popleft()
        if now_s - window[0][0] < self.criteria.steady_window_s - 1e-9:
            return False
        if not all(entry[1] for entry in window):
            return False
        tolerance = self.criteria.steady_tolerance_mm
        return all(max(e[i] for e in window) - min(e[i] for e in window) <= tolerance for i in (2, 3))

    def lost(self, now_s: float, contact: Sequence[bool]) -> int | None:
        """The agent (1 or 2) that has been out of contact for a whole window, if any."""
        for i, touching in enumerate(contact):
            if touching:
                self._out_of_contact_since[i] = None
                continue
            since = self._out_of_contact_since[i]
            if since is None:
                self._out_of_contact_since[i] = now_s
            elif now_s - since >= self.criteria.steady_window_s - 1e-9:
                return i + 1
        return None


class GraspJudge:
    """The controller's phases, tick by tick: grasp until stable (or the grasp timeout), then hold for the hold
    time unless the grasp is lost. Times are on the rig's clock; `t0_s` is the controller's first tick."""

    def __init__(
        self, criteria: GraspCriteria, *, t0_s: float, hold_s: float, grasp_timeout_s: float,
        end_on_contact_loss: bool = True,
    ) -> None:
        self.criteria = criteria
        self.end_on_contact_loss = end_on_contact_loss
        self.watch = GraspWatch(criteria)
        self.t0_s = t0_s
        self.hold_s = hold_s
        self.grasp_timeout_s = grasp_timeout_s
        self.phase = Phase.GRASP
        self.stable_after_s: float | None = None
        """From `t0_s` to the tick that found the grasp stable; None until then."""
        self.hold_start_s: float | None = None
        self._differences_mm: list[float] = []

    def update(self, now_s: float, contact: Sequence[bool], openings_mm: Sequence[float]) -> Ending | None:
        """Judge one tick (contact and measured openings after its commands); the ending once there is one.
        `phase` turns to HOLD on the tick the grasp is found stable."""
        if self.phase is Phase.GRASP:
            if self.watch.stable(now_s, contact, openings_mm):
                self.stable_after_s, self.hold_start_s = now_s - self.t0_s, now_s
                self.phase = Phase.HOLD
            elif now_s - self.t0_s >= self.grasp_timeout_s:
                return Ending.no_stable_grasp(self.grasp_timeout_s)
            return None
        assert self.hold_start_s is not None
        self._differences_mm.append(abs(openings_mm[0] - openings_mm[1]))
        lost = self.watch.lost(now_s, contact)
        if lost is not None and self.end_on_contact_loss:
            return Ending.grasp_lost(lost, now_s - self.hold_start_s)
        if now_s - self.hold_start_s >= self.hold_s - 1e-9:
            return Ending.held()
        return None

    def held_s(self, now_s: float) -> float:
        return 0.0 if self.hold_start_s is None else now_s - self.hold_start_s

    @property
    def opening_difference_mm(self) -> float | None:
        """Mean |opening 1 − opening 2| over the hold's ticks, None without a hold."""
        return statistics.fmean(self._differences_mm) if self._differences_mm else None


def verdict(ending: Ending, truth: GroundTruthReport | None, criteria: GraspCriteria) -> tuple[bool, str]:
    """Success as in the paper: held for the duration and, where the ground truth tells, no drop, no damage
    and no slip during the hold; the outcome line names every failure found."""
    held = ending.outcome is Outcome.HELD
    if truth is None:
        return held, ending.text
    problems = []
    if truth.dropped:
        problems.append("dropped")
    if truth.damaged:
        problems.append("damaged")
    slip = max(truth.slip_during_hold_mm or (0.0, 0.0))
    if slip >= criteria.no_slip_mm:
        problems.append(f"slipped {slip:.2f} mm during the hold")
    if not problems:
        return held, ending.text
    found = ", ".join(problems) + " (ground truth)"
    return False, found if held else f"{ending.text}; {found}"
