"""The controller's ticks (phases grasp and hold): step the controller, clamp and send its targets, watch
contact, and let the grasp judge decide when the grasp is stable and when the run is over.

Feedback: the controller gets the opening it asked for last tick (within the limits and one period's travel)
and the velocity of those (`gripkit.control.feedback`), as the public deployments do, so a controller that moves
by a fraction of a count a tick still integrates. The gripper is sent whole position counts (a Robotiq's 0.37 mm)
with hysteresis: the count sent changes only once the opening asked for lies `HYSTERESIS_COUNTS` past the
half-way point to the next count, so a plan hovering at a count boundary holds one count instead of toggling
between two, tick after tick.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gripkit.clock import Clock
from gripkit.control.feedback import fed_velocity_mm_s
from gripkit.control.loop.judge import GraspJudge, TactileContact, reports_contact
from gripkit.control.loop.moves import Moves, clamp_command_mm, move_call, speed_over_mm_s
from gripkit.control.loop.pair import BothGrippers
from gripkit.control.loop.phases import Ending, Phase
from gripkit.control.loop.result import TickStats
from gripkit.control.loop.step import ControllerStep, StepOutput
from gripkit.control.loop.ticklog import TickLog, TickRecord, event_json
from gripkit.control.loop.truth import TruthObserver
from gripkit.drivers.base import Gripper, GripperStatus, TactileFrame
from gripkit.errors import UsageError

HYSTERESIS_COUNTS = 0.25
"""A new count is commanded once the target lies 0.5 + this many counts from the one commanded (design choice:
a quarter count keeps a plan on the boundary from toggling between two counts every tick)."""


class GraspStep:
    """One controller tick: targets from the controller, each clamped to the gripper's limits and one period's
    travel from the opening it reported last, sent with `move()` at the speed that reaches it in one period;
    both moves go out at once through `both` (in series without it)."""

    def __init__(
        self,
        grippers: Sequence[Gripper],
        controller_step: ControllerStep,
        contact: TactileContact,
        judge: GraspJudge,
        statuses: Sequence[GripperStatus],
        *,
        period_s: float,
        force_pct: float | None,
        clock: Clock,
        log: TickLog,
        truth: TruthObserver | None,
        both: BothGrippers | None = None,
    ) -> None:
        self.grippers = grippers
        self._both = both or BothGrippers(parallel=False)
        self.controller_step = controller_step
        self.judge = judge
        self.stats = TickStats()
        self.ending: Ending | None = None
        self._contact = contact
        self._contact_min_px = judge.criteria.contact_min_px
        self._period_s = period_s
        self._force_pct = force_pct
        self._clock = clock
        self._log = log
        self._truth = truth
        self._statuses = list(statuses)
        self._commands_mm = np.array([s.opening_mm for s in statuses])
        """What the controller asked for last tick, clamped: what it is fed."""
        self._previous_mm = self._commands_mm.copy()
        self._sent_mm = self._commands_mm.copy()
        """The count each gripper was sent last (the hysteresis holds it)."""
        self._fed: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def phase(self) -> Phase:
        return self.judge.phase

    def plan(self, frames: Sequence[TactileFrame]) -> StepOutput:
        openings = self._commands_mm
        velocities = fed_velocity_mm_s(self._previous_mm, openings, self._period_s)
        self._fed = openings, velocities
        return self.controller_step([f.image for f in frames], openings, velocities)

    def command(self, planned: StepOutput, statuses: Sequence[GripperStatus]) -> Moves:
        assert self._fed is not None
        targets = planned.targets_mm
        if targets.shape != (2,):
            name = self.controller_step.controller.name
            raise UsageError(f"controller {name!r} returned {targets.shape} targets, expected 2")
        period_s = self._period_s
        commands, speeds, asked = [], [], []
        for gripper, target, before, held in zip(self.grippers, targets, statuses, self._sent_mm, strict=True):
            wanted = clamp_command_mm(gripper, float(target), before.opening_mm, period_s)
            command = whole_count_command_mm(gripper, wanted, float(held))
            asked.append(wanted)
            commands.append(command)
            speeds.append(speed_over_mm_s(gripper, abs(command - before.opening_mm), period_s))
        after = self._both.run([
            move_call(gripper, command, speed, self._force_pct)
            for gripper, command, speed in zip(self.grippers, commands, speeds, strict=True)
        ])
        self._statuses = after
        openings, velocities = self._fed
        self._previous_mm, self._commands_mm, self._sent_mm = openings, np.array(asked), np.array(commands)
        return Moves(
            openings_mm=openings.tolist(),
            velocities_mm_s=velocities.tolist(),
            targets_mm=targets.tolist(),
            commands_mm=commands,
            speeds_mm_s=speeds,
            statuses=after,
        )

    def contact(
        self, frames: Sequence[TactileFrame], planned: StepOutput, moves: Moves
    ) -> tuple[list[int], list[bool]]:
        areas = [self._contact.area_px(i, f.image) for i, f in enumerate(frames)]
        touching = [
            reports_contact(s) or a >= self._contact_min_px for s, a in zip(moves.statuses, areas, strict=True)
        ]
        return areas, touching

    def done(self, record: TickRecord) -> bool:
        self.stats.count(record)
        judge = self.judge
        grasping = judge.phase is Phase.GRASP
        self.ending = judge.update(self._clock.now(), record.contact, [s.opening_mm for s in self._statuses])
        if grasping and judge.phase is Phase.HOLD:
            if self._truth is not None:
                self._truth.mark_hold()
            self._log.write(event_json("stable_grasp", record.tick, time_s=judge.stable_after_s))
        return self.ending is not None



def whole_count_command_mm(gripper: Gripper, wanted_mm: float, held_mm: float) -> float:
    """The opening to send for one asked for (already inside the limits): the count nearest it, unless it lies
    within the hysteresis band of the count sent now (`held_mm`), which is then kept."""
    step = gripper.opening_step_mm
    if not step:
        return wanted_mm
    if abs(wanted_mm - held_mm) < (0.5 + HYSTERESIS_COUNTS) * step and gripper.limits.min_opening_mm <= held_mm:
        return held_mm
    return gripper.nearest_opening_mm(wanted_mm)
