"""`gripkit run-controller`: grasp, hold and report with a learned controller or a contact-area baseline.

Everything that can be refused is refused before anything moves: the weights file (kind, shapes, NaNs, the
encoder's embedding size), the rig (unknown object, missing device) and the controller for it. A completed
run exits 0 whether or not the grasp succeeded (the result says which); faults exit non-zero in one line
with the grippers in the safe state.

Start opening: `--start-width`, else on the simulated rig with `--object` the catalog object's width +
`gripkit.sim.variation.START_CLEARANCE_MM` (as the paper's controllers start, close to the object), else the
grippers' maximum opening. The loop's approach (`--approach-speed`, 0 = off) then closes to first contact before
the controller takes over.
"""

from __future__ import annotations

import logging
import sys
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from ..control.defaults import (
    CONTROLLERS,
    DEFAULT_APPROACH_SPEED_MM_S,
    DEFAULT_GRASP_TIMEOUT_S,
    DEFAULT_HOLD_S,
    LEARNED,
)
from .view import DISPLAY_CONNECT_HELP, DISPLAY_HELP, DISPLAY_SAVE_HELP

if TYPE_CHECKING:
    from collections.abc import Sequence

    from ..drivers.base import GripperLimits


_log = logging.getLogger(__name__)
"""Named apart from `run_controller`'s `log` (the --log file), which would shadow it there."""


def register(app: typer.Typer) -> None:
    """Add `run-controller` to the root app."""
    app.command("run-controller")(run_controller)


def run_controller(
    weights: Path | None = typer.Option(
        None, "--weights", "-w", help="Weights file (.npz); required for two-agent and single."
    ),
    controller: str = typer.Option(
        "two-agent", "--controller", "-c", help="two-agent, single (learned MPC), pd or model-mpc (baselines)."
    ),
    sim: bool = typer.Option(False, "--sim", help="Run on the simulated rig instead of hardware."),
    sim_object: str | None = typer.Option(None, "--object", help="With --sim: the catalog object to grasp."),
    rig_file: Path | None = typer.Option(None, "--rig", help="Rig file (default: ./gripkit.toml)."),
    duration: float = typer.Option(DEFAULT_HOLD_S, "--duration", help="How long to hold the stable grasp (s)."),
    start_width: float | None = typer.Option(
        None,
        "--start-width",
        help="Opening (mm) both grippers start from (default: with --sim --object the object's width + 5 mm, "
        "else their maximum opening).",
    ),
    approach_speed: float = typer.Option(
        DEFAULT_APPROACH_SPEED_MM_S,
        "--approach-speed",
        help="Close at this speed (mm/s, within the limits) until each gripper first touches, then hand over "
        "to the controller; 0 = no approach.",
    ),
    log: Path | None = typer.Option(None, "--log", help="Write the tick log here, JSON lines (default: none)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --log or --display-save file."),
    json_output: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
    realtime: bool = typer.Option(
        False, "--realtime", help="With --sim: pace the simulation to the wall clock (the same run, watchable)."
    ),
    frame_latency_ms: float = typer.Option(
        0.0, "--frame-latency-ms",
        help="With --sim: each sensor frame reaches the controller this long after exposure (ms).",
    ),
    grasp_timeout: float = typer.Option(
        DEFAULT_GRASP_TIMEOUT_S, "--grasp-timeout", help="Give up if no stable grasp by then (s)."
    ),
    rate: float | None = typer.Option(
        None, "--rate", help="Baselines only: loop rate in Hz (default: the weights' if given, else 25)."
    ),
    display: bool = typer.Option(False, "--display", help=DISPLAY_HELP),
    display_save: Path | None = typer.Option(None, "--display-save", help=DISPLAY_SAVE_HELP),
    display_connect: str | None = typer.Option(None, "--display-connect", help=DISPLAY_CONNECT_HELP),
) -> None:
    """Grasp with a controller, hold for --duration and report success, time to grasp and tick statistics."""
    from ..control.loop import run_closed_loop
    from ..errors import UsageError
    from ..interrupts import stop_signals_as_interrupt
    from ..rig import ground_truth_of, open_rig
    from ..view.live import ControlDisplay
    from ._numbers import FRAME_LATENCY_MS, LOOP_RATE_HZ, WAIT_S, WIDTH_MM, Span, check
    from ._outputs import check_output_file
    from .view import display_target, work_display

    if controller not in CONTROLLERS:
        raise UsageError(f"--controller {controller!r} is not one of {', '.join(CONTROLLERS)}")
    if sim_object is not None and not sim:
        raise UsageError("--object needs --sim (a real rig holds whatever you put in it)")
    if realtime and not sim:
        raise UsageError("--realtime needs --sim (a real rig always runs on the wall clock)")
    if frame_latency_ms and not sim:
        raise UsageError("--frame-latency-ms needs --sim (a real sensor has its own latency)")
    check("--frame-latency-ms", frame_latency_ms, FRAME_LATENCY_MS)
    if rate is not None and controller in LEARNED:
        raise UsageError(f"--rate is for the baselines; a {controller} controller runs at its weights' 1/dt")
    check("--rate", rate, LOOP_RATE_HZ)
    hold_s = Span(0, 24 * 3600, "s", low_open=True)  # up to a day: a hold may be an endurance test
    for option, value, span in (("--duration", duration, hold_s), ("--grasp-timeout", grasp_timeout, WAIT_S),
                                ("--start-width", start_width, WIDTH_MM)):
        check(option, value, span)
    if not approach_speed >= 0:
        raise UsageError(f"--approach-speed must be >= 0 mm/s (0: no approach), got {approach_speed:g}")
    if weights is None and controller in LEARNED and sim:
        from ..control.shipped import announce_demo, demo_weights_path

        weights = demo_weights_path(controller)
        announce_demo([controller])
    bundle = _load_weights(weights, controller)
    if bundle is not None and not sim and bundle.model_card.get("simulated_data"):
        _log.warning(f"{weights} was trained on simulated frames only; on a real rig it sees images it never "
                    "learnt from (train on frames from this rig)")
    if log is not None:
        check_output_file(log, "--log", force=force)
    view_target = display_target(display, display_save, display_connect, force=force)
    with stop_signals_as_interrupt():
        rig = open_rig(rig_file=rig_file, sim=sim, sim_object=sim_object, realtime=realtime,
                       frame_latency_s=frame_latency_ms / 1000.0)
        try:
            rig.check_ready()
            rig.check_speed(approach_speed, "--approach-speed")  # refused, not clamped (issue 19)
            if bundle is not None and controller == "two-agent":
                _check_agent_order(bundle, rig)
            if start_width is None and sim_object is not None:
                from ..sim.catalog import get_object

                start_width = sim_start_width_mm(get_object(sim_object).width_mm, [g.limits for g in rig.grippers])
            chosen = _controller_for(controller, bundle, rig, rate)
            meta: dict[str, Any] = {"weights": str(weights) if weights else None, "sim_object": sim_object}
            if bundle is not None:
                meta["model_card"] = bundle.model_card
            with work_display(rig, view_target, "gripkit run-controller", ControlDisplay) as view:
                result = run_closed_loop(
                    rig,
                    chosen,
                    duration_s=duration,
                    start_width_mm=start_width,
                    approach_speed_mm_s=approach_speed,
                    log=log,
                    grasp_timeout_s=grasp_timeout,
                    on_tick=None if json_output else _Progress(duration).update,
                    log_meta=meta,
                    on_frames=None if view is None else view.on_frames,
                    ground_truth=ground_truth_of(rig),
                )
        finally:
            rig.close()
    if json_output:
        import json

        typer.echo(json.dumps(result.to_json(), allow_nan=False))
    else:
        _print_table(result)
    code = run_exit_code(result)
    if code is not RunExit.HELD:
        sys.stderr.write(f"gripkit: run-controller: {result.outcome} (exit {int(code)})\n")
        raise typer.Exit(int(code))


class RunExit(IntEnum):
    """run-controller's exit code per outcome (faults and bad input keep gripkit's usual codes 2-5, 130)."""

    HELD = 0
    NO_STABLE_GRASP = 10
    GRASP_LOST = 11
    NO_CONTACT = 12
    """The approach reached the safe minimum or timed out without touching."""
    CONTRADICTED = 13
    """The loop held, but the simulated world's truth says dropped, damaged or slipped."""


def run_exit_code(result) -> RunExit:  # noqa: ANN001 - LoopResult, imported lazily
    from ..control.loop import Outcome

    if result.success:
        return RunExit.HELD
    return {
        Outcome.HELD: RunExit.CONTRADICTED,
        Outcome.NO_STABLE_GRASP: RunExit.NO_STABLE_GRASP,
        Outcome.GRASP_LOST: RunExit.GRASP_LOST,
        Outcome.APPROACH_SAFE_MINIMUM: RunExit.NO_CONTACT,
        Outcome.APPROACH_TIMED_OUT: RunExit.NO_CONTACT,
    }[result.ending]


def sim_start_width_mm(object_width_mm: float, limits: Sequence[GripperLimits]) -> float:
    """The start opening for a simulated object: its width + the nominal clearance
    (`gripkit.sim.variation.START_CLEARANCE_MM`), within every gripper's stroke."""
    from ..sim.variation import START_CLEARANCE_MM

    widest = min(lim.max_opening_mm for lim in limits)
    return max(min(object_width_mm + START_CLEARANCE_MM, widest), max(lim.min_opening_mm for lim in limits))


def _load_weights(path: Path | None, controller: str):  # noqa: ANN202 - WeightsBundle, imported lazily
    """The checked weights bundle, or None; the learned controllers refuse to run without one."""
    from ..control.weights import load_weights
    from ..errors import ConfigError

    if path is None:
        if controller in LEARNED:
            raise ConfigError(f"controller {controller!r} needs a weights file on a real rig: pass --weights W.npz "
                              "(the shipped demo weights are trained on simulated frames and run only with --sim)")
        return None
    return load_weights(path)


def _check_agent_order(bundle, rig) -> None:  # noqa: ANN001
    """The sensors differ and training fixes which one is agent 1: refuse a rig that has the weights' two sensors
    the other way round; warn when the weights were trained on other sensors altogether."""
    from ..errors import ConfigError

    trained = [str(s) for s in bundle.model_card.get("sensor_serials") or []]
    present = [sensor.serial for sensor in rig.sensors]
    if len(trained) != 2 or trained == present:
        return
    if sorted(trained) == sorted(present):
        raise ConfigError(
            f"{bundle.source}: trained with agent 1 = sensor {trained[0]} and agent 2 = {trained[1]}, but the rig "
            f"has agent 1 = {present[0]}: swap agent1 and agent2 in the rig file"
        )
    _log.warning(f"{bundle.source} was trained with sensors {', '.join(trained)}; this rig has "
                f"{', '.join(present)} (sensors differ: expect a different tactile appearance)")


def _controller_for(kind: str, bundle, rig, rate: float | None):  # noqa: ANN001, ANN202
    """A learned controller built now (its MPC bounded by the rig's limits), or a baseline factory that
    gets the no-contact references once the loop has taken them."""
    from ..control.baselines import make_controller
    from ..control.loop import BASELINE_RATE_HZ

    limits = [g.limits for g in rig.grippers]
    if kind in LEARNED:
        learned = make_controller(kind, weights=bundle, limits=limits)
        _warn_if_encoder_slow(learned.encoder, bundle.dt)
        return learned
    if rate is None:
        rate = 1.0 / bundle.dt if bundle is not None else BASELINE_RATE_HZ
    period = 1.0 / rate
    return lambda references: make_controller(kind, references=references, limits=limits, dt_s=period)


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
        from ..console import live_display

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


def _print_table(result) -> None:  # noqa: ANN001 - LoopResult
    from rich.console import Console
    from rich.table import Table

    def mm(values) -> str:  # noqa: ANN001
        return " / ".join(f"{v:.2f}" for v in values)

    table = Table(title=f"run-controller: {result.controller} at {result.rate_hz:g} Hz", show_header=False)
    table.add_column("what")
    table.add_column("value")
    table.add_row("success", "yes" if result.success else "no")
    table.add_row("outcome", result.outcome)
    approach = result.approach
    if approach is None:
        table.add_row("approach", "off")
    else:
        touched = " / ".join("-" if mm is None else f"{mm:.2f}" for mm in approach.contact_openings_mm)
        table.add_row("approach", f"{approach.duration_s:.2f} s at {approach.speed_mm_s[0]:g} mm/s, "
                      f"first contact at {touched} mm")
    ttg = result.time_to_stable_grasp_s
    table.add_row("time to stable grasp (after the approach)", "never" if ttg is None else f"{ttg:.2f} s")
    table.add_row("held", f"{result.held_s:.2f} of {result.hold_requested_s:g} s")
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
