"""The tick schedule and the one tick skeleton every phase plugs its step into.

A tick: read each sensor's latest frame, the phase's `plan` and `command`, its `contact` watch and the ground
truth (monitoring), then the tick record is logged with its events and passed to `on_tick`, and the phase
judges it (`done`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from time import perf_counter
from typing import Any, Protocol

import numpy as np

from gripkit.clock import Clock
from gripkit.control.loop.moves import Moves
from gripkit.control.loop.phases import ControlLoopError, Phase
from gripkit.control.loop.ticklog import TickLog, TickRecord, event_json, frame_json, plan_json, status_json
from gripkit.control.loop.truth import TruthObserver
from gripkit.drivers.base import GripperStatus, TactileFrame, TactileSensor

FramesCallback = Callable[[TickRecord, Sequence[TactileFrame]], None]
"""A tick's record with the frames it read: what a live view needs and the JSON record leaves out."""

PARTS = ("read", "encode", "plan", "command", "monitor", "control", "total")
"""A tick's wall latency: its parts, then `control` = encode + plan + command (frames in hand → both commands
sent) and `total` = everything from the first read to the end of the monitoring."""


class TickGrid:
    """One phase's tick slots on the rig's clock: slot n is planned at t0 + n·period, t0 = when the phase began.

    A loop a whole period behind skips to the latest slot begun (no burst of catch-up ticks on stale frames);
    skipped slots and ticks that end after their period count as missed, and a tick that ends more than the
    margin late trips the watchdog (on the rig's clock: a free-running `SimClock` does not move while a tick
    computes). Tick indices run on from `first_tick`, so they are unique over the run.
    """

    def __init__(self, clock: Clock, period_s: float, margin_s: float, *, first_tick: int) -> None:
        self.clock = clock
        self.period_s = period_s
        self.margin_s = margin_s
        self.first_tick = first_tick
        self.t0 = clock.now()
        self.planned_s = self.t0
        self.slot = 0
        self.ticks = 0
        self.missed = 0

    def wait(self) -> int:
        """Sleep until the next slot; its tick index."""
        behind = math.floor((self.clock.now() - self.t0) / self.period_s + 1e-9)
        if behind > self.slot:
            self.missed += behind - self.slot
            self.slot = behind
        self.planned_s = self.t0 + self.slot * self.period_s
        self.clock.sleep(self.planned_s - self.clock.now())
        self.ticks += 1
        return self.first_tick + self.slot

    def end_tick(self) -> None:
        """Count the tick missed if it ended after its period; raise past the margin."""
        overrun_s = self.clock.now() - (self.planned_s + self.period_s)
        self.slot += 1
        if overrun_s > 0:
            self.missed += 1
            if overrun_s > self.margin_s:
                raise ControlLoopError(
                    f"the tick overran its {self.period_s * 1000:g} ms period by {overrun_s * 1000:.1f} ms "
                    f"(more than the {self.margin_s * 1000:g} ms margin)"
                )


class Planned(Protocol):
    """What a phase's `plan` returns, as far as the skeleton reads it."""

    @property
    def encode_s(self) -> float: ...

    @property
    def plan_mm(self) -> np.ndarray | None: ...


class PhaseStep(Protocol):
    """What a phase plugs into the tick skeleton."""

    @property
    def phase(self) -> Phase: ...

    def plan(self, frames: Sequence[TactileFrame]) -> Any:
        """Decide from the frames (timed as encode + plan); returns a `Planned`."""

    def command(self, planned: Any, statuses: Sequence[GripperStatus]) -> Moves:
        """Send this tick's commands, given each gripper's last status (timed as command)."""

    def contact(self, frames: Sequence[TactileFrame], planned: Any, moves: Moves) -> tuple[list[int], list[bool]]:
        """Contact area and contact per gripper after the commands (timed as monitor)."""

    def done(self, record: TickRecord) -> bool:
        """Judge the logged tick: True when the phase is over."""


class TickRunner:
    """Runs phases tick by tick on their grids; knows the current tick and phase (for the error line) and each
    gripper's last reported status."""

    def __init__(
        self,
        sensors: Sequence[TactileSensor],
        clock: Clock,
        log: TickLog,
        *,
        truth: TruthObserver | None,
        on_tick: Callable[[TickRecord], None] | None,
        frame_timeout_s: float,
        wall: Callable[[], float] = perf_counter,
        on_frames: FramesCallback | None = None,
    ) -> None:
        self.sensors = sensors
        self.clock = clock
        self.log = log
        self.truth = truth
        self.on_tick = on_tick
        self.on_frames = on_frames
        """Called with each tick's record and the frames it read (the live view: `gripkit.view`); None: nobody."""
        self.frame_timeout_s = frame_timeout_s
        self._wall = wall
        self.tick = -1
        self.statuses: list[GripperStatus] = []
        self._step: PhaseStep | None = None

    @property
    def phase(self) -> Phase:
        return Phase.START if self._step is None else self._step.phase

    def run(self, grid: TickGrid, step: PhaseStep) -> None:
        """Tick `step` on `grid` until it is done."""
        self._step = step
        done = False
        while not done:
            self.tick = grid.wait()
            done = step.done(self._one_tick(grid.planned_s, step))
            grid.end_tick()

    def _one_tick(self, planned_s: float, step: PhaseStep) -> TickRecord:
        wall = self._wall
        start_s = self.clock.now()
        w0 = wall()
        frames = [sensor.read_latest(self.frame_timeout_s) for sensor in self.sensors]
        w1 = wall()
        planned = step.plan(frames)
        w2 = wall()
        moves = step.command(planned, self.statuses)
        self.statuses = moves.statuses
        w3 = wall()
        areas, contact = step.contact(frames, planned, moves)
        truth = None if self.truth is None else self.truth.observe()
        w4 = wall()
        encode_s = min(planned.encode_s, w2 - w1)
        record = TickRecord(
            tick=self.tick,
            phase=self.phase,
            planned_s=planned_s,
            start_s=start_s,
            latency_ms={
                "read": (w1 - w0) * 1e3,
                "encode": encode_s * 1e3,
                "plan": (w2 - w1 - encode_s) * 1e3,
                "command": (w3 - w2) * 1e3,
                "monitor": (w4 - w3) * 1e3,
                "control": (w3 - w1) * 1e3,
                "total": (w4 - w0) * 1e3,
            },
            frames=[frame_json(f) for f in frames],
            openings_mm=moves.openings_mm,
            velocities_mm_s=moves.velocities_mm_s,
            plan_mm=plan_json(planned.plan_mm),
            targets_mm=moves.targets_mm,
            commands_mm=moves.commands_mm,
            speeds_mm_s=moves.speeds_mm_s,
            status=[status_json(s) for s in self.statuses],
            contact_px=areas,
            contact=contact,
            truth=truth,
        )
        self.log.write(record.to_json())
        for event, fields in moves.events:
            self.log.write(event_json(event, self.tick, **fields))
        if self.on_tick is not None:
            self.on_tick(record)
        if self.on_frames is not None:
            self.on_frames(record, frames)
        return record
