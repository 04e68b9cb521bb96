"""The approach: close both grippers at the approach speed until each first touches, stop each where it does.

The paper's controllers start close to the object; from a wide start opening the learned and model-based ones
would take tens of seconds to get there, so the loop closes the distance first and hands over at first touch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from gripkit.clock import Clock
from gripkit.control.loop.judge import GraspCriteria, TactileContact, reports_contact
from gripkit.control.loop.moves import Moves, clamp_command_mm, move_call, unfaulted
from gripkit.control.loop.pair import BothGrippers
from gripkit.control.loop.phases import Ending, Phase
from gripkit.control.loop.schedule import TickGrid, TickRunner
from gripkit.control.loop.ticklog import TickRecord, event_json
from gripkit.drivers.base import Gripper, GripperStatus, ObjectState, TactileFrame

APPROACH_RATE_HZ = 25.0
"""The approach ticks at least this fast: the Mini's frame rate, so first touch is seen in the next frame."""
APPROACH_LEAD_PERIODS = 3.0
"""The ramp runs at most this many periods' travel past the opening a gripper last reported: that report is a
period old and position requests round to counts, so the ramp runs free; yet a gripper that lags (or a loop
that dies) is never commanded more than two periods' travel past where its fingers can be."""
APPROACH_TIMEOUT_MARGIN_S = 2.0
"""Slack over the travel time from the start opening to the safe minimum at the approach speed."""


@dataclass(frozen=True)
class ApproachReport:
    """The approach phase: how long it took, and where and how each gripper first touched."""

    speed_mm_s: tuple[float, float]
    """What each gripper ran at: the speed asked for, inside its limits and at least its minimum speed."""
    rate_hz: float
    duration_s: float
    ticks: int
    missed_ticks: int
    contact_openings_mm: tuple[float | None, float | None]
    """The opening each gripper reported when stopped at first contact; None if it touched nothing."""
    contact_by: tuple[str | None, str | None]
    """What saw the first contact: "tactile" (the contact area) or "gOBJ" (the gripper's own detection)."""
    reached_contact: bool


def approach_period_s(controller_period_s: float) -> float:
    """The faster of the controller's rate and `APPROACH_RATE_HZ`."""
    return min(controller_period_s, 1.0 / APPROACH_RATE_HZ)


def approach_speed_mm_s(gripper: Gripper, speed_mm_s: float) -> float:
    """The approach speed asked for, inside the gripper's speed limit and at least the slowest it moves at."""
    return min(max(speed_mm_s, gripper.min_speed_mm_s), gripper.limits.max_speed_mm_s)


@dataclass(frozen=True)
class _Areas:
    """An approach tick's plan: each sensor's contact area; no encoder, no MPC plan."""

    areas_px: list[int]
    encode_s: float = 0.0
    plan_mm: None = None


class ApproachStep:
    """One approach tick. A gripper whose gOBJ reports contact, or whose contact area reaches
    `approach_contact_px`, is stopped there (`stop()`: in contact it keeps its command, otherwise it halts
    where the fingers are) and only watched from then on; the others are commanded one period further along a
    ramp at their approach speed, never more than `APPROACH_LEAD_PERIODS` of travel past the opening they
    reported, and clamped like every command. Done when both touched, when an untouched gripper's ramp reached
    its safe minimum and the gripper got there, or after the travel time plus `APPROACH_TIMEOUT_MARGIN_S`.
    Each tick's two exchanges (stop, status or move) go out at once through `both` (in series without it)."""

    phase = Phase.APPROACH

    def __init__(
        self,
        grippers: Sequence[Gripper],
        contact: TactileContact,
        criteria: GraspCriteria,
        statuses: Sequence[GripperStatus],
        *,
        speed_mm_s: float,
        force_pct: float | None,
        clock: Clock,
        grid: TickGrid,
        both: BothGrippers | None = None,
    ) -> None:
        self.grippers = grippers
        self._both = both or BothGrippers(parallel=False)
        self._contact = contact
        self._criteria = criteria
        self._force_pct = force_pct
        self._clock = clock
        self._grid = grid
        self.speeds_mm_s = [approach_speed_mm_s(g, speed_mm_s) for g in grippers]
        self._ramp_mm = [s.opening_mm for s in statuses]
        self._statuses = list(statuses)
        self.touch_mm: list[float | None] = [None, None]
        self.touch_by: list[str | None] = [None, None]
        travel_s = max(
            (status.opening_mm - gripper.limits.min_opening_mm) / speed
            for gripper, status, speed in zip(grippers, statuses, self.speeds_mm_s, strict=True)
        )
        self.timeout_s = travel_s + APPROACH_TIMEOUT_MARGIN_S
        self.ending: Ending | None = None
        """Why the run ends in the approach; None while going on and once both touched."""

    def plan(self, frames: Sequence[TactileFrame]) -> _Areas:
        return _Areas([self._contact.area_px(i, f.image) for i, f in enumerate(frames)])

    def command(self, planned: _Areas, statuses: Sequence[GripperStatus]) -> Moves:
        period_s = self._grid.period_s
        targets: list[float | None] = []
        commands: list[float | None] = []
        sent_speeds: list[float | None] = []
        calls: list[Callable[[], GripperStatus]] = []
        touching = []
        for i, (gripper, status) in enumerate(zip(self.grippers, statuses, strict=True)):
            area = planned.areas_px[i]
            touches = self.touch_mm[i] is None and (
                reports_contact(status) or area >= self._criteria.approach_contact_px
            )
            touching.append(touches)
            if touches:
                self.touch_by[i] = "gOBJ" if reports_contact(status) else "tactile"
                calls.append(_unfaulted(gripper, gripper.stop))
            elif self.touch_mm[i] is not None:  # stopped at first contact: watched, not commanded
                calls.append(_unfaulted(gripper, gripper.status))
            if touches or self.touch_mm[i] is not None:
                targets.append(None)
                commands.append(None)
                sent_speeds.append(None)
                continue
            speed = self.speeds_mm_s[i]
            target = self._ramp_mm[i] - speed * period_s
            ahead = max(target, status.opening_mm - APPROACH_LEAD_PERIODS * speed * period_s)
            command = clamp_command_mm(gripper, ahead, status.opening_mm, period_s)
            calls.append(move_call(gripper, command, speed, self._force_pct))
            targets.append(target)
            commands.append(command)
            sent_speeds.append(speed)
        after = self._both.run(calls)
        events: list[tuple[str, dict[str, Any]]] = []
        for i, touches in enumerate(touching):
            if commands[i] is not None:
                self._ramp_mm[i] = commands[i]
            if touches:
                self.touch_mm[i] = after[i].opening_mm
                events.append(("first_contact", {
                    "agent": i + 1, "by": self.touch_by[i], "contact_px": planned.areas_px[i],
                    "opening_mm": self.touch_mm[i], "time_s": self._clock.now() - self._grid.t0,
                }))
        self._statuses = after
        return Moves(
            openings_mm=[s.opening_mm for s in statuses],
            velocities_mm_s=[0.0 if c is None else -v for c, v in zip(commands, self.speeds_mm_s, strict=True)],
            targets_mm=targets,
            commands_mm=commands,
            speeds_mm_s=sent_speeds,
            statuses=after,
            events=events,
        )

    def contact(self, frames: Sequence[TactileFrame], planned: _Areas, moves: Moves) -> tuple[list[int], list[bool]]:
        return planned.areas_px, [touch is not None for touch in self.touch_mm]

    def done(self, record: TickRecord) -> bool:
        if None not in self.touch_mm:
            return True
        grippers, statuses = self.grippers, self._statuses
        bottomed = [
            g.name for g, s, ramp, touch in zip(grippers, statuses, self._ramp_mm, self.touch_mm, strict=True)
            if touch is None and ramp <= g.limits.min_opening_mm and s.object is ObjectState.AT_TARGET
        ]
        if bottomed:
            self.ending = Ending.approach_safe_minimum(bottomed, min(g.limits.min_opening_mm for g in grippers))
        elif self._clock.now() - self._grid.t0 >= self.timeout_s:
            untouched = [
                f"{g.name} at {s.opening_mm:.1f} mm"
                for g, s, touch in zip(grippers, statuses, self.touch_mm, strict=True) if touch is None
            ]
            self.ending = Ending.approach_timed_out(self.timeout_s, untouched)
        return self.ending is not None


def _unfaulted(gripper: Gripper, read: Callable[[], GripperStatus]) -> Callable[[], GripperStatus]:
    return lambda: unfaulted(gripper, read())


def run_approach(runner: TickRunner, step: ApproachStep, grid: TickGrid) -> tuple[ApproachReport, Ending | None]:
    """Tick the approach to its end; stop the grippers that touched nothing if it failed; log and report it.
    The ending is None when both grippers touched (the controller takes over from there)."""
    runner.run(grid, step)
    if step.ending is not None:
        statuses = list(runner.statuses)
        for i, (gripper, touch) in enumerate(zip(step.grippers, step.touch_mm, strict=True)):
            if touch is None:
                statuses[i] = unfaulted(gripper, gripper.stop())
        runner.statuses = statuses
    report = ApproachReport(
        speed_mm_s=(step.speeds_mm_s[0], step.speeds_mm_s[1]),
        rate_hz=1.0 / grid.period_s,
        duration_s=runner.clock.now() - grid.t0,
        ticks=grid.ticks,
        missed_ticks=grid.missed,
        contact_openings_mm=(step.touch_mm[0], step.touch_mm[1]),
        contact_by=(step.touch_by[0], step.touch_by[1]),
        reached_contact=step.ending is None,
    )
    event = "approach_done" if step.ending is None else "approach_failed"
    outcome = None if step.ending is None else step.ending.text
    runner.log.write(event_json(event, runner.tick, outcome=outcome, **asdict(report)))
    return report, step.ending
