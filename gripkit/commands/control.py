"""`gripkit run-controller`: grasp, hold and report with a learned controller or a contact-area baseline.

Everything that can be refused is refused before anything moves: the weights file (kind, shapes, NaNs, the
encoder's embedding size), the rig (unknown object, missing device) and the controller for it. The exit code
says how the grasp ended (`RunExit`); faults exit non-zero in one line with the grippers in the safe state.

On the simulated rig a run is one `gripkit evaluate` run (`gripkit.evaluate.runs.run_judged`) of the object, seed
and variation asked for, judged by the world's truth as evaluate judges it: the two commands give one verdict.
On a real rig the loop's own judge decides (contact and settled openings; slip and damage are not observable).

Start opening: `--start-width`, else on the simulated rig the object's width plus the run's clearance (as the
paper's controllers start, close to the object: `gripkit.control.opening.start_near_mm`), else the grippers'
maximum opening. The loop's approach (`--approach-speed`, 0 = off) then closes to first contact before the
controller takes over.
"""

from __future__ import annotations

import logging
import sys
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from gripkit import params
from gripkit.commands.view import DISPLAY_CONNECT_HELP, DISPLAY_HELP, DISPLAY_SAVE_HELP
from gripkit.control.defaults import APPROACH_SPEED, CONTROLLER, GRASP_TIMEOUT, HOLD, LOOP_RATE, ControllerKind
from gripkit.evaluate.defaults import RUN_SEED, RUN_VARY
from gripkit.sim.latency import FRAME_LATENCY_MS

if TYPE_CHECKING:

    pass


_log = logging.getLogger(__name__)
"""Named apart from `run_controller`'s `log` (the --log file), which would shadow it there."""


def register(app: typer.Typer) -> None:
    """Add `run-controller` to the root app."""
    app.command("run-controller")(run_controller)


def run_controller(
    weights: Path | None = typer.Option(
        None, "--weights", "-w", help="Weights file (.npz) of two-agent and single (with --sim: the shipped demo "
        "weights unless given; a real rig needs one)."
    ),
    controller: str = params.option(CONTROLLER, "--controller", "-c"),
    sim: bool = typer.Option(False, "--sim", help="Run on the simulated rig instead of hardware."),
    sim_object: str | None = typer.Option(None, "--object", help="With --sim (required there): the catalog object "
                                          "to grasp."),
    seed: int = params.option(RUN_SEED, lead="With --sim: "),
    vary: str = params.option(RUN_VARY, lead="With --sim: "),
    catalog: Path | None = typer.Option(None, "--catalog", help="With --sim: a TOML file of your own objects "
                                        "([objects.NAME] as in the packaged catalog), beside the packaged ones."),
    no_box: bool = typer.Option(False, "--no-box", help="Learned controllers: no plan box around first touch "
                                "(the plan is bounded by the gripper's limits only)."),
    rig_file: Path | None = typer.Option(None, "--rig", help="Rig file (default: ./gripkit.toml)."),
    duration: float = params.option(HOLD, "--hold"),
    old_duration: float | None = typer.Option(None, "--duration", hidden=True, help="Old name of --hold."),
    start_width: float | None = typer.Option(
        None,
        "--start-width",
        help="Opening (mm) both grippers start from (default: with --sim --object the object's width + 5 mm, "
        "else their maximum opening).",
    ),
    approach_speed: float = params.option(APPROACH_SPEED, "--approach-speed"),
    log: Path | None = typer.Option(None, "--log", help="Write the tick log here, JSON lines (default: none)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --log or --display-save file."),
    json_output: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
    realtime: bool | None = typer.Option(
        None, "--realtime/--no-realtime", help="With --sim: pace the simulation to the wall clock (the same run, "
        "watchable). Default: on when a live viewer shows the run (--display, --display-connect).", show_default=False,
    ),
    frame_latency_ms: float = params.option(FRAME_LATENCY_MS, lead="With --sim: "),
    grasp_timeout: float = params.option(GRASP_TIMEOUT, "--grasp-timeout"),
    rate: float | None = params.option(LOOP_RATE, "--rate", lead="Baselines only: "),
    display: bool = typer.Option(False, "--display", help=DISPLAY_HELP),
    display_save: Path | None = typer.Option(None, "--display-save", help=DISPLAY_SAVE_HELP),
    display_connect: str | None = typer.Option(None, "--display-connect", help=DISPLAY_CONNECT_HELP),
) -> None:
    """Grasp with a controller, hold for --hold and report success, time to grasp and tick statistics."""
    from gripkit.commands._numbers import WIDTH_MM, check
    from gripkit.commands._outputs import check_output_file
    from gripkit.commands.view import display_target, work_display
    from gripkit.control.loop import LoopSettings, run_closed_loop
    from gripkit.errors import UsageError
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.rig.assembly import open_rig
    from gripkit.view.live import ControlDisplay

    if old_duration is not None:
        _log.warning("--duration is now --hold (the name evaluate uses); the old name goes in the next release")
        duration = old_duration
    kind = ControllerKind.parse(controller, "--controller")
    if sim_object is not None and sim:
        from gripkit.commands._names import object_name

        sim_object = object_name(sim_object, catalog)
    if sim_object is not None and not sim:
        raise UsageError("--object needs --sim (a real rig holds whatever you put in it)")
    if sim and sim_object is None:
        raise UsageError("--sim needs --object NAME: the catalog object to grasp (gripkit evaluate lists them)")
    for option, given in (("--catalog", catalog is not None), ("--vary", vary != RUN_VARY.default),
                          ("--seed", seed != RUN_SEED.default)):
        if given and not sim:
            raise UsageError(f"{option} needs --sim (it describes the simulated world)")
    if realtime is not None and not sim:
        raise UsageError("--realtime needs --sim (a real rig always runs on the wall clock)")
    realtime = bool(display or display_connect) if realtime is None else realtime
    if frame_latency_ms and not sim:
        raise UsageError("--frame-latency-ms needs --sim (a real sensor has its own latency)")
    check("--frame-latency-ms", frame_latency_ms, FRAME_LATENCY_MS)
    if rate is not None and kind.learned:
        raise UsageError(f"--rate is for the baselines; a {kind} controller runs at its weights' 1/dt")
    for spec, value, option in ((LOOP_RATE, rate, "--rate"), (HOLD, duration, "--hold"),
                                (GRASP_TIMEOUT, grasp_timeout, "--grasp-timeout"), (RUN_SEED, seed, "--seed")):
        params.check_flag(spec, value, option)
    check("--start-width", start_width, WIDTH_MM)
    if not approach_speed >= 0:
        raise UsageError(f"--approach-speed must be >= 0 mm/s (0: no approach), got {approach_speed:g}")
    if weights is None and kind.learned and sim:
        from gripkit.control.bundle.shipped import announce_demo, demo_weights_path

        weights = demo_weights_path(kind)
        announce_demo([kind])
    bundle = _load_weights(weights, kind)
    if bundle is not None and not sim and bundle.model_card.get("simulated_data"):
        _log.warning(f"{weights} was trained on simulated frames only; on a real rig it sees images it never "
                    "learnt from (train on frames from this rig)")
    if log is not None:
        check_output_file(log, "--log", force=force)
    view_target = display_target(display, display_save, display_connect, force=force)
    meta: dict[str, Any] = {"weights": str(weights) if weights else None, "sim_object": sim_object}
    if bundle is not None:
        meta["model_card"] = bundle.model_card
    progress = None if json_output else _Progress(duration).update
    if sim:
        assert sim_object is not None
        judged = _run_simulated(
            kind, weights, bundle, sim_object, seed=seed, vary=vary, catalog=catalog, hold_s=duration,
            grasp_timeout_s=grasp_timeout, start_width_mm=start_width, approach_speed_mm_s=approach_speed,
            frame_latency_ms=frame_latency_ms, plan_box=not no_box, realtime=realtime, log=log, meta=meta,
            progress=progress, view_target=view_target, rate_hz=rate,
        )
        result, code = judged.loop, sim_exit_code(judged)
        assert result is not None
        _report(result, json_output, judged)
    else:
        with stop_signals_as_interrupt(), open_rig(rig_file=rig_file, sim=False) as rig:
            rig.check_ready()
            rig.check_speed(approach_speed, "--approach-speed")  # refused, not clamped
            _check_agent_order(kind, bundle, rig)
            chosen = _controller_for(kind, bundle, rig, rate)
            with work_display(rig, view_target, "gripkit run-controller", ControlDisplay) as view:
                result = run_closed_loop(
                    rig, chosen,
                    LoopSettings(duration_s=duration, start_width_mm=start_width,
                                 approach_speed_mm_s=approach_speed, grasp_timeout_s=grasp_timeout,
                                 plan_box_mm=LoopSettings.plan_box_mm if not no_box else None),
                    log=log, on_tick=progress, log_meta=meta, on_frames=None if view is None else view.on_frames,
                )
        code = run_exit_code(result)
        _report(result, json_output, None)
    if code is not RunExit.HELD:
        ending = f"{judged.outcome.value}: {judged.reason}" if sim else result.outcome
        sys.stderr.write(f"gripkit: run-controller: {ending} (exit {int(code)})\n")
        raise typer.Exit(int(code))


def _run_simulated(
    kind: ControllerKind, weights: Path | None, bundle: Any, sim_object: str, *, seed: int, vary: str,
    catalog: Path | None, hold_s: float, grasp_timeout_s: float, start_width_mm: float | None,
    approach_speed_mm_s: float, frame_latency_ms: float, plan_box: bool, realtime: bool, log: Path | None,
    meta: dict[str, Any], progress: Any, view_target: Any, rate_hz: float | None,
) -> Any:
    """One evaluation run of the object (the world's verdict), with this command's log, progress and live view."""
    from gripkit.commands.view import work_display
    from gripkit.evaluate.runs import RunHooks, RunSpec, run_judged
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.sim.catalog import catalog_for
    from gripkit.sim.variation import parse_vary
    from gripkit.view.live import ControlDisplay

    catalog_for(catalog).get(sim_object)  # an unknown object or a bad catalog is refused before anything starts
    spec = RunSpec(
        object_name=sim_object, controller=kind, index=0, seed=seed, parts=parse_vary(vary), hold_s=hold_s,
        grasp_timeout_s=grasp_timeout_s, weights_path=str(weights) if weights else None,
        frame_latency_s=frame_latency_ms / 1000.0, plan_box=plan_box,
        catalog_path=None if catalog is None else str(catalog), start_width_mm=start_width_mm,
        approach_speed_mm_s=approach_speed_mm_s, rate_hz=rate_hz,
    )

    def around(rig, start):  # noqa: ANN001, ANN202
        rig.check_ready()
        if approach_speed_mm_s is not None:
            rig.check_speed(approach_speed_mm_s, "--approach-speed")  # refused, not clamped
        _check_agent_order(kind, bundle, rig)
        with work_display(rig, view_target, "gripkit run-controller", ControlDisplay) as view:
            return start(None if view is None else view.on_frames)

    hooks = RunHooks(log=log, log_meta=meta, on_tick=progress, realtime=realtime, around=around,
                     stop_when_decided=False)
    with stop_signals_as_interrupt():
        return run_judged(spec, hooks)


def _report(result, json_output: bool, judged) -> None:  # noqa: ANN001 - LoopResult, RunResult | None
    if json_output:
        import json

        data = result.to_json()
        if judged is not None:  # the world's verdict, as evaluate gives it
            data = {**data, "success": judged.success, "outcome": judged.outcome.value, "reason": judged.reason,
                    "loop_outcome": result.outcome, "judged_by": "the simulated world (as gripkit evaluate)",
                    "time_to_stable_grasp_s": judged.time_to_stable_grasp_s, "held_s": judged.held_s,
                    "peak_force_n": judged.peak_force_n, "variation": judged.variation}
        from gripkit.files.jsonsafe import finite_or_null

        typer.echo(json.dumps(finite_or_null(data), allow_nan=False))
    else:
        _print_table(result, judged)


class RunExit(IntEnum):
    """run-controller's exit code per outcome (faults and bad input keep gripkit's usual codes 2-5, 130)."""

    HELD = 0
    NO_STABLE_GRASP = 10
    GRASP_LOST = 11
    """Lost, unsettled or held too short during the hold."""
    NO_CONTACT = 12
    """The approach reached the safe minimum or timed out without touching."""
    DROPPED_DAMAGED_OR_SLIPPED = 13
    """The simulated world says the object dropped, was damaged or slipped."""


def sim_exit_code(judged) -> RunExit:  # noqa: ANN001 - RunResult, imported lazily
    """The exit code of the world's verdict (`gripkit.evaluate.judge.Outcome`) of a simulated run."""
    from gripkit.evaluate.judge import Outcome

    return {
        Outcome.SUCCESS: RunExit.HELD,
        Outcome.APPROACH_FAILED: RunExit.NO_CONTACT,
        Outcome.NO_STABLE_GRASP: RunExit.NO_STABLE_GRASP,
        Outcome.LOST: RunExit.GRASP_LOST,
        Outcome.UNSETTLED: RunExit.GRASP_LOST,
        Outcome.HOLD_TOO_SHORT: RunExit.GRASP_LOST,
        Outcome.SLIPPED: RunExit.DROPPED_DAMAGED_OR_SLIPPED,
        Outcome.DROPPED: RunExit.DROPPED_DAMAGED_OR_SLIPPED,
        Outcome.DAMAGED: RunExit.DROPPED_DAMAGED_OR_SLIPPED,
    }[judged.outcome]


def run_exit_code(result) -> RunExit:  # noqa: ANN001 - LoopResult, imported lazily
    from gripkit.control.loop import Outcome

    if result.success:
        return RunExit.HELD
    return {
        Outcome.HELD: RunExit.DROPPED_DAMAGED_OR_SLIPPED,
        Outcome.NO_STABLE_GRASP: RunExit.NO_STABLE_GRASP,
        Outcome.GRASP_LOST: RunExit.GRASP_LOST,
        Outcome.APPROACH_SAFE_MINIMUM: RunExit.NO_CONTACT,
        Outcome.APPROACH_TIMED_OUT: RunExit.NO_CONTACT,
    }[result.ending]


def _load_weights(path: Path | None, kind: ControllerKind):  # noqa: ANN202 - WeightsBundle, imported lazily
    """The checked weights bundle, or None; the learned controllers refuse to run without one."""
    from gripkit.control.bundle.weights import load_weights
    from gripkit.errors import ConfigError

    if path is None:
        if kind.learned:
            raise ConfigError(f"controller {kind.value!r} needs a weights file on a real rig: pass --weights W.npz "
                              "(the shipped demo weights are trained on simulated frames and run only with --sim)")
        return None
    return load_weights(path)


def _check_agent_order(kind: ControllerKind, bundle, rig) -> None:  # noqa: ANN001
    """The library's agent-order check of two-agent weights against the rig's sensors (`check_agent_order`)."""
    from gripkit.control.bundle.checks import check_agent_order

    if kind is not ControllerKind.TWO_AGENT or bundle is None:
        return
    warning = check_agent_order(bundle, [sensor.serial for sensor in rig.sensors])
    if warning is not None:
        _log.warning(warning)


def _controller_for(kind: ControllerKind, bundle, rig, rate: float | None):  # noqa: ANN001, ANN202
    """The library's controller for the rig (`controller_for`), warning when this machine encodes too slowly."""
    from gripkit.control.factory import controller_for

    chosen = controller_for(kind, weights=bundle, limits=[g.limits for g in rig.grippers], rate_hz=rate)
    if kind.learned:
        _warn_if_encoder_slow(chosen.encoder, bundle.dt)
    return chosen


ENCODER_SHARE_OF_PERIOD = 0.5
"""The encoder may take this share of a control period; reading frames, planning and commanding need the rest."""


def _warn_if_encoder_slow(encoder, period_s: float) -> None:  # noqa: ANN001 - TactileEncoder
    """One line when this machine cannot encode a tick's frames within its share of the control period."""
    tick_ms = encoder.tick_ms()
    budget_ms = ENCODER_SHARE_OF_PERIOD * period_s * 1000.0
    if tick_ms > budget_ms:
        _log.warning(f"the encoder takes {tick_ms:.0f} ms a tick on this machine ({encoder.provider}), more than "
                    f"{budget_ms:.0f} ms of the {period_s * 1000:.0f} ms control period: ticks will be missed "
                    "(use a smaller backbone, or a GPU build of onnxruntime)")


class _Progress:
    """One line to stderr when the phase changes (only on a terminal)."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self.phase: str | None = None
        from gripkit.console import live_display

        self.enabled = live_display()

    def update(self, record) -> None:  # noqa: ANN001 - TickRecord
        if not self.enabled or record.phase == self.phase:
            return
        self.phase = record.phase
        text = {
            "approach": "approaching: closing until each gripper first touches",
            "grasp": "closing towards a stable grasp",
            "hold": f"stable grasp: holding for {self.duration_s:g} s",
        }
        sys.stderr.write(f"{text.get(record.phase, record.phase)}\n")


def _print_table(result, judged=None) -> None:  # noqa: ANN001 - LoopResult, the world's RunResult on --sim
    from rich.console import Console
    from rich.table import Table

    def mm(values) -> str:  # noqa: ANN001
        return " / ".join(f"{v:.2f}" for v in values)

    table = Table(title=f"run-controller: {result.controller} at {result.rate_hz:g} Hz", show_header=False)
    table.add_column("what")
    table.add_column("value")
    if judged is None:
        table.add_row("success", "yes" if result.success else "no")
        table.add_row("outcome", result.outcome)
    else:  # the world judges, as gripkit evaluate does
        table.add_row("success (the world's, as evaluate)", "yes" if judged.success else "no")
        table.add_row("outcome", f"{judged.outcome.value}: {judged.reason}")
        table.add_row("the loop's own view", result.outcome)
    approach = result.approach
    if approach is None:
        table.add_row("approach", "off")
    else:
        touched = " / ".join("-" if mm is None else f"{mm:.2f}" for mm in approach.contact_openings_mm)
        table.add_row("approach", f"{approach.duration_s:.2f} s at {approach.speed_mm_s[0]:g} mm/s, "
                      f"first contact at {touched} mm")
    ttg = result.time_to_stable_grasp_s if judged is None else judged.time_to_stable_grasp_s
    table.add_row("time to stable grasp (after the approach)", "never" if ttg is None else f"{ttg:.2f} s")
    held = result.held_s if judged is None else judged.held_s
    table.add_row("held", f"{held:.2f} of {judged.spec.hold_s if judged else result.hold_requested_s:g} s")
    table.add_row("final openings (agent 1 / 2)", f"{mm(result.final_openings_mm)} mm")
    diff = result.opening_difference_mm
    table.add_row("opening difference (hold mean)", "-" if diff is None else f"{diff:.2f} mm")
    truth = result.ground_truth
    if truth is None:
        table.add_row("slip / damage", "not observable on hardware")
    else:
        during = "-" if truth.slip_during_hold_mm is None else mm(truth.slip_during_hold_mm)
        table.add_row("slip during hold (ground truth)", f"{during} mm")
        table.add_row("damaged / dropped (ground truth)", f"{'yes' if truth.damaged else 'no'} / "
                      f"{'yes' if truth.dropped else 'no'}")
        table.add_row("peak force (ground truth)", f"{truth.max_force_n[0]:.1f} / {truth.max_force_n[1]:.1f} N")
    total = result.latency["total"]
    if result.timed_on_wall:
        table.add_row("ticks (missed)", f"{result.ticks} ({result.missed_ticks})")
        table.add_row("rate achieved", f"{result.achieved_rate_hz:.2f} Hz")
    else:
        table.add_row("ticks", str(result.ticks))
        table.add_row("rate, missed ticks", "not measured (simulated clock)")
    if result.wall_lag_max_s is not None:
        table.add_row("paced to the wall", f"behind by at most {result.wall_lag_max_s * 1000:.0f} ms")
    control = result.latency["control"]
    table.add_row("tick latency median / p99 (wall)", f"{total.median_ms:.2f} / {total.p99_ms:.2f} ms")
    table.add_row("  of which encode+plan+command", f"{control.median_ms:.2f} / {control.p99_ms:.2f} ms")
    table.add_row("repeated frames (agent 1 / 2)", f"{result.repeated_frames[0]} / {result.repeated_frames[1]}")
    table.add_row("log", str(result.log_path) if result.log_path else "none (--log FILE writes one)")
    Console().print(table)
