"""The bi-manual slippage routine: four sub-trials per trial, labelled image pairs on both sides of slip.

Per trial (its plan drawn and checked by `gripkit.collect.plan`): open both grippers, take each sensor's
no-contact reference, grasp with both towards the initial width (the light-contact frames recorded on the way),
then four sub-trials in which the active gripper opens step by step to the slippage opening while the stationary
one holds, and on by a few counts past where the object slides. Between sub-trials the active gripper returns to
the initial width, the stationary one opens slightly, and the roles swap. The first active gripper alternates
between kept trials, as the protocol says. The `empty` material instead closes both grippers gradually.

The runner only sees a `Rig` and the dataset writer; it never knows whether the rig is simulated.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gripkit.collect.grasp import confirm_grasp, shows_contact
from gripkit.collect.plan import TrialPlan, check_plan, light_contact_start_mm, pregrasp_opening_mm
from gripkit.dataset import DatasetWriter, FrameRecord, SubTrialWriter, TrialStatus, TrialWriter
from gripkit.dataset.labels import FramePhase, SlipSource, expected_slip, frame_slips
from gripkit.dataset.protocol import Protocol
from gripkit.drivers.base import GripperStatus, ObjectState, Rig, TactileFrame
from gripkit.errors import DeviceError, GripkitError

NUDGE_MM = 0.1
MAX_NUDGES = 10
"""How the last step of a sub-trial closes the gap a gripper's position resolution leaves (1 mm at most)."""
SlipProbe = Callable[[int], bool]
"""Whether an agent's grip still holds the object without sliding: the simulated world's truth
(`gripkit.rig.assembly.slip_probe_of`); a real rig has none, and its slippage opening is the routine's measured
width."""


@dataclass(frozen=True)
class FrameProgress:
    """What the live display shows after each recorded pair."""

    trial: str
    sub_trial: int
    frame: int
    frames_per_sub_trial: int
    active_agent: int
    openings_mm: tuple[float, float]
    rate_hz: float
    dropped_frames: int
    frames: tuple[TactileFrame, ...] = ()
    """The pair just recorded, agent 1's first (the live view shows them: `gripkit.view`)."""


ProgressCallback = Callable[[FrameProgress], None]


class Lift(typing.Protocol):
    """How a rig lifts the held object between grasp and sub-trials (`gripkit.rig.lift.LiftStep`)."""

    def lift(self) -> None: ...
    def lower(self) -> None: ...


class SlippageRunner:
    """Runs trials of the slippage routine on a rig, writing through a `DatasetWriter`."""

    def __init__(
        self,
        rig: Rig,
        writer: DatasetWriter,
        protocol: Protocol,
        *,
        progress: ProgressCallback | None = None,
        place_object: Callable[[], None] | None = None,
        lift: Lift | None = None,
        slip_probe: SlipProbe | None = None,
    ) -> None:
        self.rig = rig
        self.place_object = place_object
        self.slip_probe = slip_probe
        """On the simulated rig: opening steps go on until the world says the active grip slides."""
        """Puts the object back between the open fingers before each grasp: on a simulated rig the world's
        reset (a dropped object stays dropped otherwise); None on hardware, where it rests on the rig's support."""
        self.lift = lift
        """Lifts the grasped object before the sub-trials and lowers it after them (`gripkit.rig.lift`); None on the
        simulated rig, whose world lifts the object once the grasp carries it."""
        self.writer = writer
        self.protocol = protocol
        self.progress = progress
        self.position = "before the first trial"
        """Where the routine is, for a stop line: the trial and sub-trial in flight."""
        self._last_counters = [-1, -1]
        self._last_status: list[GripperStatus | None] = [None, None]
        self._commanded_mm = [math.nan, math.nan]
        self._frame_times: list[float] = []
        self._frame = 0
        self._references: list[np.ndarray] = []
        self._last_shots: list[TactileFrame] = []

    # ---- public -------------------------------------------------------------------------------------------

    def run_trial(self, plan: TrialPlan) -> str:
        """Record one whole trial; on any failure keep what was written, mark it interrupted and re-raise."""
        check_plan(self.rig, self.protocol, plan)
        trial = self.writer.begin_trial(
            material=plan.material,
            sim_object=plan.sim_object,
            seed=plan.seed,
            nominal_initial_width_mm=plan.nominal_initial_width_mm,
            nominal_slip_opening_mm=plan.nominal_slip_opening_mm,
            initial_width_mm=plan.initial_width_mm,
            slip_opening_mm=plan.slip_opening_mm,
            first_active_agent=plan.first_active_agent,
        )
        sub: SubTrialWriter | None = None
        try:
            self.position = f"in {trial.name} (grasp)"
            self._start_trial(plan, trial)
            grasped = _Pending()
            if plan.holds_object:
                self._frame = 0
                self._grasp(plan, trial.name, plan.active_agent(1), grasped)
            for index in range(1, self.protocol.sub_trials + 1):
                self.position = f"in {trial.name} sub-trial {index}"
                active = plan.active_agent(index)
                sub = trial.begin_sub_trial(index, active, plan.slip_opening_mm)
                self._frame = len(grasped.pairs) if index == 1 else 0
                source = None
                if not plan.holds_object:
                    self._empty_sub_trial(plan, trial.name, index, active, sub)
                else:
                    for pair in grasped.pairs if index == 1 else ():
                        sub.add_pair(*pair)
                    source = self._slip_sub_trial(plan, trial.name, index, active, sub)
                sub.commit(mm_per_count=self._mm_per_count(), source=source)  # labelled: `gripkit.dataset.labels`
                sub = None
                if index < self.protocol.sub_trials and plan.holds_object:
                    self._between_sub_trials(plan, active)
        except BaseException as exc:
            reason = describe_interruption(exc)
            if sub is not None:
                _quietly(lambda: sub.abort(reason))
            _quietly(lambda: trial.finish(TrialStatus.INTERRUPTED, reason))
            raise
        trial.finish(TrialStatus.COMPLETE)
        self.position = f"after {trial.name} (complete)"  # until the next trial begins
        if self.lift is not None and plan.holds_object:
            self.position += ", lowering the lift"
            self.lift.lower()  # the trial is written and complete; a failure here stops the session
        return trial.name

    # ---- the routine --------------------------------------------------------------------------------------

    def _start_trial(self, plan: TrialPlan, trial: TrialWriter) -> None:
        """Open, take the references, place the object."""
        if not plan.holds_object:
            start = self.protocol.empty.start_width_mm
        else:
            start = pregrasp_opening_mm(self.rig, self.protocol, plan)
        self._move_both(start, self.protocol.motion.return_speed_mm_s)
        self.rig.clock.sleep(self.protocol.motion.settle_after_grasp_s)
        self._references = []
        for agent, sensor in enumerate(self.rig.sensors, start=1):
            self._references.append(sensor.capture_reference(self.protocol.reference_frames))
            trial.write_reference(agent, self._references[-1])
        if self.place_object is not None and plan.holds_object:
            self.place_object()

    def _grasp(self, plan: TrialPlan, trial_name: str, active: int, sub: _Pending) -> None:
        """Close both onto the object (keeping light-contact pairs in count steps, `Supervision`, for sub-trial 1,
        which begins once the grasp is confirmed), confirm, lift."""
        m, supervision = self.protocol.motion, self.protocol.supervision
        if supervision.light_contact_frames:
            opening = light_contact_start_mm(self.rig, self.protocol, plan)
            self._move_both(opening, m.grasp_speed_mm_s)
            self._restart_velocities()
            step = self._count_mm()
            recorded = 0
            while recorded < supervision.light_contact_frames and opening > plan.initial_width_mm:
                opening = max(opening - step, plan.initial_width_mm)
                self._move_both(opening, m.step_speed_mm_s)
                self.rig.clock.sleep(m.settle_after_step_s)
                before = list(self._last_status)
                shots = self._read_pair()
                statuses = [self._status(1), self._status(2)]
                if any(self._touching(a, shots[a - 1], statuses[a - 1]) for a in (1, 2)):
                    self._record(plan, trial_name, 1, active, sub, FramePhase.GRASP, shots, statuses, before)
                    recorded += 1
        self._move_both(plan.initial_width_mm, m.grasp_speed_mm_s)
        self.rig.clock.sleep(m.settle_after_grasp_s)
        if plan.grasp_check:
            statuses = [self._status(1), self._status(2)]
            confirm_grasp(self.rig, self._references, statuses, plan.material, plan.initial_width_mm,
                          frame_timeout_s=m.frame_timeout_s)
        if self.lift is not None:
            self.lift.lift()

    def _slip_sub_trial(
        self, plan: TrialPlan, trial_name: str, index: int, active: int, sub: SubTrialWriter
    ) -> SlipSource:
        """The active gripper opens step by step toward the slippage opening while the stationary one holds, then
        goes past it (`Supervision.past_slip_counts`). With a slip probe the steps stop at the first that no
        longer holds, or go on count by count past the planned opening until one does."""
        m, probe = self.protocol.motion, self.slip_probe
        gripper = self.rig.grippers[active - 1]
        pairs = self.protocol.pairs_per_sub_trial
        self._restart_velocities()
        start_mm = min(max(self._status(active).opening_mm, plan.initial_width_mm), plan.slip_opening_mm)
        held_mm: float | None = None
        slid = False
        targets = [float(t) for t in np.linspace(start_mm, plan.slip_opening_mm, pairs)]
        while not slid:
            if targets:
                target = targets.pop(0)
            elif probe is None:
                break
            else:  # the planned opening still holds: open on by a count until the grip slides
                target = self._last_status[active - 1].opening_mm + self._count_mm()
                if target > gripper.limits.max_opening_mm:
                    raise DeviceError(
                        f"{gripper.name}: the object still holds at {self._last_status[active - 1].opening_mm:.2f} "
                        f"mm, the limit; its slippage opening lies beyond (check the material's slip_opening_mm)"
                    )
            self._command(active, target, m.step_speed_mm_s)
            ended = gripper.wait_motion(m.move_timeout_s)
            if probe is None and not targets:
                self._reach_slip_opening(plan, active, ended)
            self.rig.clock.sleep(m.settle_after_step_s)
            slid = probe is not None and not probe(active)
            self._record(plan, trial_name, index, active, sub, FramePhase.PAST_SLIP if slid else FramePhase.OPEN)
            if not slid:
                held_mm = self._last_status[active - 1].opening_mm
        if held_mm is None:
            raise DeviceError(f"{gripper.name}: nothing held at the first opening step "
                              f"({self._last_status[active - 1].opening_mm:.2f} mm): the object is not between the "
                              "fingers, or the grasp is too light (check initial_width_mm); the sub-trial is "
                              "kept as interrupted", settings=("initial_width_mm",))
        self._past_slip(plan, trial_name, index, active, sub, held_mm, already=1 if slid else 0)
        return SlipSource.ROUTINE if probe is None else SlipSource.WORLD

    def _past_slip(
        self, plan: TrialPlan, trial_name: str, index: int, active: int, sub: SubTrialWriter, held_mm: float,
        already: int,
    ) -> None:
        """Frames one, two, ... counts past the slippage opening (`held_mm`), ending at the first whose sensor
        shows no contact: what the grip looks like when it is too open."""
        m, gripper = self.protocol.motion, self.rig.grippers[active - 1]
        for counts in range(already + 1, self.protocol.supervision.past_slip_counts + 1):
            if already and not self._touching(active, self._last_shots[active - 1], self._last_status[active - 1]):
                return
            self._command(active, min(held_mm + counts * self._count_mm(), gripper.limits.max_opening_mm),
                          m.step_speed_mm_s)
            gripper.wait_motion(m.move_timeout_s)
            self.rig.clock.sleep(m.settle_after_step_s)
            self._record(plan, trial_name, index, active, sub, FramePhase.PAST_SLIP)
            already = counts

    def _reach_slip_opening(self, plan: TrialPlan, active: int, ended: GripperStatus) -> None:
        """The last step must end at or past the slippage opening: a gripper's position resolution (0.37 mm
        on a 2F-85) can round the command just short of it, so nudge it open until it is there."""
        gripper = self.rig.grippers[active - 1]
        target = plan.slip_opening_mm
        for _ in range(MAX_NUDGES):
            if expected_slip(plan.material, active, active, ended.opening_mm, plan.slip_opening_mm):
                return
            target = min(target + NUDGE_MM, gripper.limits.max_opening_mm)
            self._command(active, target, self.protocol.motion.step_speed_mm_s)
            ended = gripper.wait_motion(self.protocol.motion.move_timeout_s)
        if not expected_slip(plan.material, active, active, ended.opening_mm, plan.slip_opening_mm):
            # Labelled complete, the folder would name an opening the gripper never slipped at.
            raise DeviceError(
                f"{gripper.name}: stopped at {ended.opening_mm:.2f} mm ({ended.object.value}), short of the "
                f"slippage opening {plan.slip_opening_mm:.2f} mm (limit {gripper.limits.max_opening_mm:g} mm); "
                "the sub-trial is kept as interrupted"
            )

    def _empty_sub_trial(self, plan: TrialPlan, trial_name: str, index: int, active: int, sub: SubTrialWriter) -> None:
        e = self.protocol.empty
        self._move_both(e.start_width_mm, self.protocol.motion.return_speed_mm_s)
        self._restart_velocities()
        touching = [False, False]
        for frame in range(self.protocol.pairs_per_sub_trial):
            target = max(e.floor_width_mm, e.start_width_mm - frame * e.closing_step_mm)
            for agent in (1, 2):
                if not touching[agent - 1]:
                    self._command(agent, target, self.protocol.motion.step_speed_mm_s)
            for agent, gripper in enumerate(self.rig.grippers, start=1):
                ended = gripper.wait_motion(self.protocol.motion.move_timeout_s)
                touching[agent - 1] = e.stop_on_contact and ended.object is ObjectState.CONTACT_CLOSING
            self.rig.clock.sleep(self.protocol.motion.settle_after_step_s)
            self._record(plan, trial_name, index, active, sub, FramePhase.CLOSE)

    def _between_sub_trials(self, plan: TrialPlan, active: int) -> None:
        stationary = 3 - active
        m = self.protocol.motion
        self._command(active, plan.initial_width_mm, m.return_speed_mm_s)
        self.rig.grippers[active - 1].wait_motion(m.move_timeout_s)
        relaxed = min(
            self._status(stationary).opening_mm + m.stationary_relax_mm,
            self.rig.grippers[stationary - 1].limits.max_opening_mm,
        )
        self._command(stationary, relaxed, m.step_speed_mm_s)
        self.rig.grippers[stationary - 1].wait_motion(m.move_timeout_s)
        self.rig.clock.sleep(m.settle_between_sub_trials_s)

    # ---- devices ------------------------------------------------------------------------------------------

    def _command(self, agent: int, opening_mm: float, speed_mm_s: float) -> None:
        gripper = self.rig.grippers[agent - 1]
        self._commanded_mm[agent - 1] = opening_mm
        self._last_status[agent - 1] = gripper.move(
            opening_mm, speed_mm_s=speed_mm_s, force_pct=self.protocol.motion.force_pct
        )

    def _move_both(self, opening_mm: float, speed_mm_s: float) -> None:
        for agent in (1, 2):
            self._command(agent, opening_mm, speed_mm_s)
        for gripper in self.rig.grippers:
            gripper.wait_motion(self.protocol.motion.move_timeout_s)

    def _status(self, agent: int) -> GripperStatus:
        status = self.rig.grippers[agent - 1].status()
        self._last_status[agent - 1] = status
        return status

    def _count_mm(self) -> float:
        """One position step of the coarser gripper (a Robotiq count), or `NUDGE_MM` for continuous ones."""
        steps = [g.opening_step_mm for g in self.rig.grippers if g.opening_step_mm]
        return max(steps) if steps else NUDGE_MM

    def _mm_per_count(self) -> tuple[float | None, ...]:
        return tuple(g.opening_step_mm for g in self.rig.grippers)

    def _touching(self, agent: int, shot: TactileFrame, status: GripperStatus) -> bool:
        """The gripper stopped on something, or its sensor shows an imprint against this trial's reference."""
        stopped = status.object in (ObjectState.CONTACT_CLOSING, ObjectState.CONTACT_OPENING)
        return stopped or shows_contact(shot.image, self._references[agent - 1])

    def _read_pair(self) -> list[TactileFrame]:
        frames: list[TactileFrame] = []
        for i, sensor in enumerate(self.rig.sensors):
            shot = sensor.read_next(self._last_counters[i], self.protocol.motion.frame_timeout_s)
            self._last_counters[i] = shot.counter
            frames.append(shot)
        self._last_shots = frames
        return frames

    def _restart_velocities(self) -> None:
        """A sub-trial's first velocities are measured from here: not over the moves between sub-trials."""
        self._status(1)
        self._status(2)

    def _record(
        self, plan: TrialPlan, trial_name: str, sub_index: int, active: int, sub: SubTrialWriter | _Pending,
        phase: FramePhase,
        frames: list[TactileFrame] | None = None, statuses: list[GripperStatus] | None = None,
        previous: list[GripperStatus | None] | None = None,
    ) -> None:
        """Write one pair (read now unless given, with the statuses read after it, and those before them for the
        velocities) as frame `self._frame`."""
        previous = list(self._last_status) if previous is None else previous
        frames = frames if frames is not None else self._read_pair()
        statuses = statuses if statuses is not None else [self._status(1), self._status(2)]
        velocities = [_velocity(before, now) for before, now in zip(previous, statuses, strict=True)]
        slip = [frame_slips(agent, active, phase) for agent in (1, 2)]
        record = FrameRecord(
            index=self._frame,
            sensor_timestamps_s=(frames[0].timestamp_s, frames[1].timestamp_s),
            sensor_counters=(frames[0].counter, frames[1].counter),
            commanded_opening_mm=(self._commanded_mm[0], self._commanded_mm[1]),
            measured_opening_mm=(statuses[0].opening_mm, statuses[1].opening_mm),
            velocity_mm_s=(velocities[0], velocities[1]),
            object=(statuses[0].object.value, statuses[1].object.value),
            fault=(statuses[0].fault, statuses[1].fault),
            current_ma=(statuses[0].current_ma, statuses[1].current_ma),
            slip=(slip[0], slip[1]),
            phase=phase,
        )
        sub.add_pair((frames[0].image, frames[1].image), record)
        self._report(trial_name, sub_index, self._frame, active, statuses, frames)
        self._frame += 1

    def _report(
        self, trial_name: str, sub_index: int, frame: int, active: int, statuses: list[GripperStatus],
        frames: list[TactileFrame],
    ) -> None:
        now = self.rig.clock.now()
        self._frame_times = [*self._frame_times[-24:], now]
        span = self._frame_times[-1] - self._frame_times[0]
        rate = (len(self._frame_times) - 1) / span if span > 0 else 0.0
        if self.progress is not None:
            self.progress(
                FrameProgress(
                    trial=trial_name,
                    sub_trial=sub_index,
                    frame=frame,
                    frames_per_sub_trial=self.protocol.pairs_per_sub_trial,
                    active_agent=active,
                    openings_mm=(statuses[0].opening_mm, statuses[1].opening_mm),
                    rate_hz=rate,
                    dropped_frames=sum(s.dropped_frames for s in self.rig.sensors),
                    frames=tuple(frames),
                )
            )


class _Pending:
    """Pairs of the grasp, kept until sub-trial 1 begins (a grasp on nothing leaves no sub-trial behind)."""

    def __init__(self) -> None:
        self.pairs: list[tuple[tuple[np.ndarray, ...], FrameRecord]] = []

    def add_pair(self, images: tuple[np.ndarray, ...], record: FrameRecord) -> None:
        self.pairs.append((images, record))


def _velocity(before: GripperStatus | None, now: GripperStatus) -> float:
    if before is None or now.timestamp_s <= before.timestamp_s:
        return 0.0
    return (now.opening_mm - before.opening_mm) / (now.timestamp_s - before.timestamp_s)


def describe_interruption(exc: BaseException) -> str:
    """One line for trial.json saying why a trial stopped."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted by the user (Ctrl-C)"
    if isinstance(exc, GripkitError):
        return " ".join(str(exc).split())
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def _quietly(action: Callable[[], object]) -> None:
    """Best effort while already failing: the first error is the one the user must see."""
    try:
        action()
    except Exception:  # noqa: BLE001
        pass
