"""One evaluation run: a fresh simulated rig drawn from the run's seed, the closed loop, the world's verdict.

Each run opens the grippers a little wider than the object, approaches to first touch, then hands over to the
controller, on the rig's free-running clock (or paced to the wall), and records what the judge and the opening
traces (the paper's Fig. 4) need from every tick. `gripkit run-controller --sim` is one such run
(`run_judged`), so it and `gripkit evaluate` give the same verdict for the same object, seed and variation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from gripkit.control.defaults import ControllerKind
from gripkit.control.loop import LoopResult, TickRecord
from gripkit.errors import GripkitError, one_line
from gripkit.evaluate.judge import LoopView, Outcome, Verdict, WorldSample, judge
from gripkit.sim.variation import VaryPart

TRACE_PERIOD_S = 0.1
"""Opening traces keep one sample per this much simulated time (10 Hz, the learned controllers' rate)."""


@dataclass(frozen=True)
class RunSpec:
    """What one run is: picklable, so a run process can be handed one."""

    object_name: str
    controller: ControllerKind
    index: int
    """The run's number within its (object, controller) cell, from 0."""
    seed: int
    """Draws the run's variation and the world's slip jitter; the same for every controller of an object and index."""
    parts: frozenset[VaryPart]
    hold_s: float
    grasp_timeout_s: float
    weights_path: str | None = None
    """The learned controller's weights file; None: the untrained `weights init` demo bundle, built in the run."""
    frame_latency_s: float = 0.0
    plan_box: bool = True
    """A learned plan stays near first touch (`LoopSettings.plan_box_mm`); False measures what was learned alone."""
    catalog_path: str | None = None
    """A lab's own catalog file, whose objects join the shipped ones (`gripkit.sim.catalog.load_catalog`)."""
    start_width_mm: float | None = None
    """The grippers' start opening; None: the variation's (the object's width plus a drawn clearance)."""
    approach_speed_mm_s: float | None = None
    """None: the loop's default."""
    rate_hz: float | None = None
    """The baselines' loop rate; None: `BASELINE_RATE_HZ` (a learned controller runs at its weights' rate)."""
    log_path: str | None = None
    """Where the run writes its tick log (`gripkit evaluate --logs`); None: no log."""

    @property
    def log_name(self) -> str:
        """The tick log's file name: object, controller and run number (`evaluate --logs DIR`)."""
        return f"{self.object_name}-{self.controller}-{self.index:03d}.jsonl"


@dataclass(frozen=True)
class Trace:
    """Both measured openings over a run, from the first tick; `handover_s` and `loop_hold_s` mark when the
    controller took over and when the loop's contact watch began its hold."""

    time_s: tuple[float, ...] = ()
    opening_1_mm: tuple[float, ...] = ()
    opening_2_mm: tuple[float, ...] = ()
    handover_s: float | None = None
    loop_hold_s: float | None = None


@dataclass(frozen=True)
class RunResult:
    spec: RunSpec
    outcome: Outcome
    reason: str
    time_to_stable_grasp_s: float | None = None
    """The world's: from the hand-over (after the approach) to the first stable tick."""
    loop_time_to_stable_grasp_s: float | None = None
    """When the loop's own contact watch began its hold, from the hand-over."""
    held_s: float = 0.0
    slip_during_hold_mm: float | None = None
    loop_outcome: str | None = None
    approach_s: float | None = None
    peak_force_n: float | None = None
    """The largest normal force of either gripper over the run (ground truth)."""
    variation: dict[str, Any] = field(default_factory=dict)
    trace: Trace = field(default_factory=Trace)
    wall_s: float = 0.0
    loop: LoopResult | None = field(default=None, compare=False)
    """The loop's own report, when it ran to its end (not kept in JSON: the verdict above is the world's)."""

    @property
    def success(self) -> bool:
        return self.outcome is Outcome.SUCCESS

    def to_json(self) -> dict[str, Any]:
        data = asdict(replace(self, loop=None))
        data.pop("loop")
        spec = data.pop("spec")
        spec["parts"] = sorted(p.value for p in self.spec.parts)
        data["outcome"] = self.outcome.value
        data["trace"] = {k: list(v) if isinstance(v, tuple) else v for k, v in data["trace"].items()}
        return {**spec, **data}


def failed(spec: RunSpec, outcome: Outcome, reason: str, wall_s: float = 0.0) -> RunResult:
    """A run that produced no loop result (a fault, a crash)."""
    return RunResult(spec=spec, outcome=outcome, reason=reason, wall_s=wall_s)


HOLD_MARGIN_S = 5.0
"""The loop holds this much longer than the judged hold: its contact watch may begin the hold before the world
is stable, and the world's whole hold should still fit. The run stops as soon as the world has decided."""
DECIDE_EVERY_TICKS = 5
"""How often (in controller ticks) the recorder asks the judge whether the hold has already succeeded."""


class _Decided(Exception):
    """Raised from the tick hook once nothing later can change the verdict: the world has dropped or damaged the
    object (neither can be undone), or has held it stably for the whole hold. The loop stops there (grippers put
    in the safe state) instead of running out its own hold or grasp time-out."""


class _Recorder:
    """Keeps, from the loop's `on_tick`, the world samples of the controller's ticks and the opening trace."""

    def __init__(
        self, hold_s: float, also: Callable[[TickRecord], None] | None = None, *, stop_when_decided: bool = True
    ) -> None:
        self.also = also
        self.stop_when_decided = stop_when_decided
        self.hold_s = hold_s
        self.samples: list[WorldSample] = []
        self.handover_s: float | None = None
        self.loop_hold_at_s: float | None = None
        """When the loop's own contact watch began its hold phase."""
        self.t0: float | None = None
        self.peak_force_n = 0.0
        self.trace: tuple[list[float], list[float], list[float]] = ([], [], [])

    def __call__(self, record: TickRecord) -> None:
        if self.also is not None:
            self.also(record)
        if self.t0 is None:
            self.t0 = record.start_s
        truth = record.truth or {}
        self.peak_force_n = max(self.peak_force_n, *(a["normal_force_n"] for a in truth.get("agents", ())), 0.0)
        if record.phase != "approach":
            if self.handover_s is None:
                self.handover_s = record.planned_s
            if record.phase == "hold" and self.loop_hold_at_s is None:
                self.loop_hold_at_s = record.start_s
            self.samples.append(WorldSample.of(record))
        times = self.trace[0]
        t = record.start_s - self.t0
        if not times or t - times[-1] >= TRACE_PERIOD_S - 1e-6:
            times.append(round(t, 3))
            self.trace[1].append(round(record.status[0]["opening_mm"], 3))
            self.trace[2].append(round(record.status[1]["opening_mm"], 3))
        if not self.stop_when_decided:
            return
        if truth.get("dropped") or truth.get("damaged"):
            raise _Decided("stopped: the world dropped or damaged the object")
        if record.phase != "approach" and len(self.samples) % DECIDE_EVERY_TICKS == 0:
            assert self.handover_s is not None
            if self.samples[-1].time_s - self.handover_s >= self.hold_s:
                verdict = judge(self.samples, self.handover_s, self.hold_s, LoopView("running", None, False, 0))
                if verdict.outcome is Outcome.SUCCESS and verdict.held_s >= self.hold_s - 1e-6:
                    raise _Decided("stopped: the world has held the object stably for the whole hold")

    def finished_trace(self) -> Trace:
        def since(t: float | None) -> float | None:
            return None if t is None or self.t0 is None else round(t - self.t0, 3)

        return Trace(tuple(self.trace[0]), tuple(self.trace[1]), tuple(self.trace[2]), since(self.handover_s),
                     since(self.loop_hold_at_s))


@dataclass(frozen=True)
class RunHooks:
    """What `gripkit run-controller --sim` adds to a run: its tick log, a progress or live-view hook, the wall."""

    log: str | Path | IO[str] | None = None
    log_meta: dict[str, Any] = field(default_factory=dict)
    on_tick: Callable[[TickRecord], None] | None = None
    realtime: bool = False
    around: Callable[[Any, Callable[[Any], LoopResult]], LoopResult] | None = None
    """Runs the loop: called with the rig (built, nothing moved yet) and `start(on_frames)`; it may check the rig
    and open a live view around the run. None: `start(None)`."""
    stop_when_decided: bool = True
    """End the run once the world's verdict is settled (evaluate); False runs the loop to its own end, which
    gives the same verdict (what happens after a drop, damage or a whole hold cannot change it)."""


def run_one(spec: RunSpec) -> RunResult:
    """Run `spec` on its own simulated rig and judge it; a loop fault is that run's outcome, not an exception."""
    wall = time.perf_counter()
    try:
        # a logged run goes to the loop's own end, so its log ends in an end record with the verdict
        return run_judged(spec, RunHooks(log=spec.log_path, stop_when_decided=spec.log_path is None))
    except GripkitError as exc:  # ControlLoopError among them: the grippers were put in the safe state
        result = failed(spec, Outcome.FAULT, one_line(exc), wall_s=time.perf_counter() - wall)
        return replace(result, variation=getattr(exc, "variation", {}), trace=getattr(exc, "trace", Trace()))


def run_judged(spec: RunSpec, hooks: RunHooks | None = None) -> RunResult:
    """Run `spec` and judge it by the world's truth; a loop fault raises (its `variation` and `trace` attached)."""
    from gripkit.sim.catalog import catalog_for
    from gripkit.sim.rig import build_sim_rig
    from gripkit.sim.variation import draw_variation

    hooks = hooks or RunHooks()
    wall = time.perf_counter()
    catalog = catalog_for(spec.catalog_path)
    variation = draw_variation(catalog.get(spec.object_name), catalog.gel, spec.seed, spec.parts)
    recorder = _Recorder(spec.hold_s, hooks.on_tick, stop_when_decided=hooks.stop_when_decided)
    result = None
    decided: str | None = None
    try:
        with build_sim_rig(spec.object_name, seed=spec.seed, variation=variation,
                           frame_latency_s=spec.frame_latency_s, realtime=hooks.realtime,
                           catalog_path=spec.catalog_path) as rig:
            from gripkit.control.loop import LoopSettings, run_closed_loop

            limits = [g.limits for g in rig.grippers]
            start_mm = spec.start_width_mm if spec.start_width_mm is not None else variation.start_width_mm(limits)
            extra = {} if spec.approach_speed_mm_s is None else {"approach_speed_mm_s": spec.approach_speed_mm_s}
            # The loop's contact watch decides only the hand-over to the hold; the world's truth judges the rest.
            settings = LoopSettings(duration_s=spec.hold_s + HOLD_MARGIN_S, start_width_mm=start_mm,
                                    grasp_timeout_s=spec.grasp_timeout_s, end_on_contact_loss=False,
                                    plan_box_mm=LoopSettings.plan_box_mm if spec.plan_box else None, **extra)
            meta = {"sim_object": spec.object_name, "seed": spec.seed, "variation": variation.to_json(),
                    **hooks.log_meta}

            def verdict_json(ended: LoopResult) -> dict[str, Any]:
                verdict = _verdict(spec, recorder, ended, None)
                return {"outcome": verdict.outcome.value, "success": verdict.outcome is Outcome.SUCCESS,
                        "reason": verdict.reason, "judged_by": "the simulated world (as gripkit evaluate)"}

            def start(on_frames: Any) -> LoopResult:
                return run_closed_loop(rig, _controller(spec, limits), settings, on_tick=recorder,
                                       ground_truth=rig.ground_truth, log=hooks.log, on_frames=on_frames,
                                       log_meta=meta, on_end=verdict_json)

            result = start(None) if hooks.around is None else hooks.around(rig, start)
    except _Decided as stop:
        decided = str(stop)
    except GripkitError as exc:
        exc.variation, exc.trace = variation.to_json(), recorder.finished_trace()  # type: ignore[attr-defined]
        raise
    verdict, loop = _verdict(spec, recorder, result, decided), _loop_view(recorder, result, decided)
    return RunResult(
        spec=spec,
        outcome=verdict.outcome,
        reason=verdict.reason,
        time_to_stable_grasp_s=verdict.stable_after_s,
        loop_time_to_stable_grasp_s=loop.stable_after_s,
        held_s=verdict.held_s,
        slip_during_hold_mm=verdict.slip_during_hold_mm,
        loop_outcome=loop.outcome,
        approach_s=None if recorder.handover_s is None or recorder.t0 is None else recorder.handover_s - recorder.t0,
        peak_force_n=recorder.peak_force_n,
        variation=variation.to_json(),
        trace=recorder.finished_trace(),
        wall_s=time.perf_counter() - wall,
        loop=result,
    )


def _loop_view(recorder: _Recorder, result: LoopResult | None, decided: str | None) -> LoopView:
    if result is None:
        return LoopView(decided or "stopped", _since(recorder.loop_hold_at_s, recorder.handover_s), False,
                        recorder.peak_force_n)
    return LoopView(result.outcome, result.time_to_stable_grasp_s,
                    result.approach is not None and not result.approach.reached_contact, recorder.peak_force_n)


def _verdict(spec: RunSpec, recorder: _Recorder, result: LoopResult | None, decided: str | None) -> Verdict:
    """The world's verdict on what the recorder saw (the same whether the loop ran out or was stopped)."""
    return judge(recorder.samples, recorder.handover_s, spec.hold_s, _loop_view(recorder, result, decided))


def _since(t: float | None, origin: float | None) -> float | None:
    return None if t is None or origin is None else t - origin


def _controller(spec: RunSpec, limits):  # noqa: ANN001, ANN202 - an OpeningController or the loop's factory
    """The run's controller (`controller_for`); a learned one without a weights file gets the untrained bundle."""
    from gripkit.control.bundle.demo_weights import init_weights
    from gripkit.control.bundle.weights import load_weights
    from gripkit.control.factory import controller_for

    kind = spec.controller
    bundle = None
    if kind.learned:
        bundle = load_weights(spec.weights_path) if spec.weights_path else init_weights(kind)
    return controller_for(kind, weights=bundle, limits=limits, rate_hz=spec.rate_hz)
