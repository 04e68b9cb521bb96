"""The controller's ticks (phases grasp and hold): step the controller, clamp and send its targets, watch
contact, and let the grasp judge decide when the grasp is stable and when the run is over.

Feedback: the controller gets the opening commanded last tick and the velocity of the commands, as the public
deployments do (a Robotiq reports its opening in 0.37 mm counts: fed back, a slow plan would round to "no
motion" and stall). The clamp keeps the commands within one period's travel of the fingers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ...clock import Clock
from ...drivers.base import Gripper, GripperStatus, TactileFrame
from ...errors import UsageError
from .judge import GraspJudge, TactileContact, reports_contact
from .moves import Moves, clamp_command_mm, move_call, speed_over_mm_s
from .pair import BothGrippers
from .phases import Ending, Phase
from .result import TickStats
from .step import ControllerStep, StepOutput
from .ticklog import TickLog, TickRecord, event_json
from .truth import TruthObserver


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
        self._previous_mm = self._commands_mm.copy()
        self._fed: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def phase(self) -> Phase:
        return self.judge.phase

    def plan(self, frames: Sequence[TactileFrame]) -> StepOutput:
        openings = self._commands_mm
        velocities = (openings - self._previous_mm) / self._period_s
        self._fed = openings, velocities
        return self.controller_step([f.image for f in frames], openings, velocities)

    def command(self, planned: StepOutput, statuses: Sequence[GripperStatus]) -> Moves:
        assert self._fed is not None
        targets = planned.targets_mm
        if targets.shape != (2,):
            name = self.controller_step.controller.name
            raise UsageError(f"controller {name!r} returned {targets.shape} targets, expected 2")
        period_s = self._period_s
        commands, speeds = [], []
        for gripper, target, before in zip(self.grippers, targets, statuses, strict=True):
            command = clamp_command_mm(gripper, float(target), before.opening_mm, period_s)
            commands.append(command)
            speeds.append(speed_over_mm_s(gripper, abs(command - before.opening_mm), period_s))
        after = self._both.run([
            move_call(gripper, command, speed, self._force_pct)
            for gripper, command, speed in zip(self.grippers, commands, speeds, strict=True)
        ])
        self._statuses = after
        openings, velocities = self._fed
        self._previous_mm, self._commands_mm = openings, np.array(commands)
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

