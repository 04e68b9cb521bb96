"""A whole run: start, approach, grasp and hold; the safe state on any fault; the result.

Both grippers are commanded at once each tick (`pair.BothGrippers`; `parallel_commands=False` sends them in
series, agent 1 first).

Watchdog (every phase): a device error, a gripper fault (a major gFLT), a tick that ends more than the overrun
margin after its period, a non-finite target, a log that cannot be written, or Ctrl-C → `rig.go_safe()` at
once, then one line (`ControlLoopError`, or `Interrupted`) naming the tick, the phase and the cause; minor
gFLT warnings are only logged. A run that ends normally leaves each gripper on its last command (holding).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

from gripkit.clock import Clock, ClockKind, PacedClock
from gripkit.control.loop.approach import ApproachReport, ApproachStep, approach_period_s, run_approach
from gripkit.control.loop.grasp import GraspStep
from gripkit.control.loop.judge import GraspJudge, TactileContact, verdict
from gripkit.control.loop.pair import BothGrippers
from gripkit.control.loop.phases import ControlLoopError, Ending
from gripkit.control.loop.result import LoopResult, TickStats
from gripkit.control.loop.schedule import FramesCallback, TickGrid, TickRunner
from gripkit.control.loop.settings import LoopSettings, check_force, start_widths_mm
from gripkit.control.loop.start import open_to_start
from gripkit.control.loop.step import (
    ControllerFactory,
    ControllerStep,
    bound_by_the_rig,
    bound_near_touch,
    build_controller,
    controller_period_s,
)
from gripkit.control.loop.ticklog import TickLog, TickRecord, end_json, error_json, event_json, start_json
from gripkit.control.loop.truth import GroundTruth, TruthObserver
from gripkit.control.opening import OpeningController
from gripkit.drivers.base import Rig
from gripkit.guard import guarded


def run_closed_loop(
    rig: Rig,
    controller: OpeningController | ControllerFactory,
    settings: LoopSettings,
    *,
    log: str | Path | IO[str] | None = None,
    on_tick: Callable[[TickRecord], None] | None = None,
    log_meta: dict[str, Any] | None = None,
    parallel_commands: bool = True,
    on_frames: FramesCallback | None = None,
    ground_truth: GroundTruth | None = None,
    on_end: Callable[[LoopResult], dict[str, Any] | None] | None = None,
) -> LoopResult:
    """Open to the start width, approach, grasp with `controller`, hold for `settings.duration_s`, and report.

    `controller` is an `OpeningController`, or a factory called with each sensor's no-contact reference frame
    once they are taken. `log` is the tick log (a path, an open text stream, or None); `on_tick` is called with
    every tick's record once it is logged; `log_meta` is added to the log's header; `parallel_commands` sends
    each tick's two commands at once (True) or agent 1's, then agent 2's; `on_frames` is called after `on_tick`
    with the record and the tick's frames (the live view). `ground_truth` reads a simulated world's state, observed
    each tick for the log and the report (the command layer passes it in; hardware has none). `on_end` gives what
    the log's end record carries beside the result (the simulated world's verdict). Raises `ControlLoopError` (or
    `Interrupted` on Ctrl-C) after putting the grippers in the safe state.
    """
    starts = start_widths_mm(rig, settings.start_width_mm)
    check_force(rig, settings.force_pct)
    tick_log = TickLog(log)
    try:
        with BothGrippers(parallel_commands) as both:
            loop = ClosedLoop(rig, settings, clock=rig.clock, log=tick_log, on_tick=on_tick, both=both,
                              on_frames=on_frames, ground_truth=ground_truth, on_end=on_end)
            return loop.run(controller, starts, log_meta or {})
    finally:
        tick_log.close()


class ClosedLoop:
    """One run on `rig`: its phases in order, the safe state on any fault, and the result."""

    def __init__(
        self,
        rig: Rig,
        settings: LoopSettings,
        *,
        clock: Clock,
        log: TickLog,
        on_tick: Callable[[TickRecord], None] | None = None,
        both: BothGrippers | None = None,
        on_frames: FramesCallback | None = None,
        ground_truth: GroundTruth | None = None,
        on_end: Callable[[LoopResult], dict[str, Any] | None] | None = None,
    ) -> None:
        self.rig = rig
        self.on_end = on_end
        self.both = both or BothGrippers(parallel=False)
        self.settings = settings
        self.clock = clock
        self.log = log
        self.truth = None if ground_truth is None else TruthObserver(ground_truth)
        self.runner = TickRunner(
            rig.sensors, clock, log, truth=self.truth, on_tick=on_tick, frame_timeout_s=settings.frame_timeout_s,
            on_frames=on_frames,
        )

    def run(
        self, controller: OpeningController | ControllerFactory, starts: tuple[float, float], log_meta: dict[str, Any]
    ) -> LoopResult:
        if isinstance(controller, OpeningController):
            controller_period_s(controller, self.settings.rate_hz)  # refuse a wrong rate before anything moves
        runner = self.runner
        with guarded(self.rig, "closed loop", where=self._where,
                     on_stop=lambda line: self.log.write_quietly(error_json(runner.tick, runner.phase, line)),
                     error=lambda line, cause: ControlLoopError(line, cause=cause, tick=runner.tick)):
            result = self._phases(controller, starts, log_meta)
        result = replace(result, log_path=self.log.path)
        self.log.write(end_json(result.to_json(), None if self.on_end is None else self.on_end(result)))
        return result

    def _phases(
        self, controller: OpeningController | ControllerFactory, starts: tuple[float, float], log_meta: dict[str, Any]
    ) -> LoopResult:
        rig, settings, runner, clock = self.rig, self.settings, self.runner, self.clock
        runner.statuses, references = open_to_start(rig, starts, settings.force_pct)
        controller = build_controller(controller, references)
        period_s = controller_period_s(controller, settings.rate_hz)
        bound_by_the_rig(controller, rig)
        approach_s = approach_period_s(period_s)
        contact = TactileContact(references)
        self.log.write(
            start_json(
                settings,
                controller=controller.name,
                period_s=period_s,
                start_width_mm=starts,
                start_openings_mm=[status.opening_mm for status in runner.statuses],
                overrun_margin_s=settings.margin_s(period_s),
                approach_period_s=approach_s,
                approach_margin_s=settings.margin_s(approach_s),
                rig=rig.describe(),
                clock_start_s=clock.now(),
            )
            | log_meta
        )
        approach: ApproachReport | None = None
        if settings.approaching:
            grid = TickGrid(clock, approach_s, settings.margin_s(approach_s), first_tick=0)
            step = ApproachStep(
                rig.grippers, contact, settings.criteria, runner.statuses,
                speed_mm_s=settings.approach_speed_mm_s, force_pct=settings.force_pct, clock=clock, grid=grid,
                both=self.both,
            )
            approach, ending = run_approach(runner, step, grid)
            if ending is not None:
                return self._result(controller, period_s, starts, ending, approach, None, None)
            if settings.plan_box_mm is not None and bound_near_touch(
                controller, rig, approach.contact_openings_mm, settings.plan_box_mm
            ):
                self.log.write(event_json("plan_box", runner.tick, low_mm=list(controller.mpc.bounds.p_min_mm),
                                          high_mm=list(controller.mpc.bounds.p_max_mm)))
        grid = TickGrid(clock, period_s, settings.margin_s(period_s), first_tick=runner.tick + 1)
        judge = GraspJudge(
            settings.criteria, t0_s=grid.t0, hold_s=settings.duration_s, grasp_timeout_s=settings.grasp_timeout_s,
            end_on_contact_loss=settings.end_on_contact_loss,
        )
        with ControllerStep(controller) as controller_step:
            grasp = GraspStep(
                rig.grippers, controller_step, contact, judge, runner.statuses,
                period_s=period_s, force_pct=settings.force_pct, clock=clock, log=self.log, truth=self.truth,
                both=self.both,
            )
            runner.run(grid, grasp)
        assert grasp.ending is not None
        return self._result(controller, period_s, starts, grasp.ending, approach, grasp, grid)

    def _result(
        self,
        controller: OpeningController,
        period_s: float,
        starts: tuple[float, float],
        ending: Ending,
        approach: ApproachReport | None,
        grasp: GraspStep | None,
        grid: TickGrid | None,
    ) -> LoopResult:
        judge = None if grasp is None else grasp.judge
        held_s = 0.0 if judge is None else judge.held_s(self.clock.now())
        truth = None if self.truth is None else self.truth.report()
        success, outcome = verdict(ending, truth, self.settings.criteria)
        stats = TickStats() if grasp is None else grasp.stats
        statuses = self.runner.statuses
        return LoopResult(
            controller=controller.name,
            rate_hz=1.0 / period_s,
            hold_requested_s=self.settings.duration_s,
            start_width_mm=starts,
            success=success,
            outcome=outcome,
            ending=ending.outcome,
            stable_grasp=judge is not None and judge.stable_after_s is not None,
            time_to_stable_grasp_s=None if judge is None else judge.stable_after_s,
            held_s=held_s,
            final_openings_mm=(statuses[0].opening_mm, statuses[1].opening_mm),
            opening_difference_mm=None if judge is None else judge.opening_difference_mm,
            ticks=stats.ticks,
            missed_ticks=0 if grid is None else grid.missed,
            achieved_rate_hz=stats.achieved_rate_hz,
            latency=stats.latency(),
            repeated_frames=(stats.repeated_frames[0], stats.repeated_frames[1]),
            ground_truth=truth,
            approach=approach,
            clock=ClockKind.of(self.clock),
            wall_lag_max_s=self.clock.max_lag_s if isinstance(self.clock, PacedClock) else None,
        )

    def _where(self) -> str:
        tick = self.runner.tick
        return f"{'before the first tick' if tick < 0 else f'at tick {tick}'} ({self.runner.phase})"

