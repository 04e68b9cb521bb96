"""`gripkit collect`: the slippage data-collection routine, with live progress and a summary of what it wrote."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gripkit import params
from gripkit.collect import settings
from gripkit.commands.view import DISPLAY_CONNECT_HELP, DISPLAY_HELP, DISPLAY_SAVE_HELP
from gripkit.dataset.widths import INITIAL_WIDTH, SLIP_OPENING

if TYPE_CHECKING:
    from gripkit.collect.session import CollectionRequest, Review
    from gripkit.dataset.protocol import MaterialPreset

PRESET_WIDTHS = {spec.name: spec for spec in (INITIAL_WIDTH, SLIP_OPENING)}
"""--initial-width and --slip-width override the material preset's widths: the preset's specs check them."""
MEASURED = "Measured on this rig (overrides the preset): "


def register(app: typer.Typer) -> None:
    """Add `collect` to the root app."""
    app.command("collect")(collect)


def collect(
    material: str = typer.Option(..., "--material", "-m",
                                 help="Material preset, e.g. wood or foam (an unknown name lists them all)."),
    sim: bool = typer.Option(False, "--sim", help="Run on the simulated rig instead of hardware."),
    sim_object: str | None = typer.Option(
        None, "--object", help="With --sim: the catalog object to hold (default: the material's block)."
    ),
    catalog: Path | None = typer.Option(None, "--catalog", help="With --sim: a TOML file of your own objects "
                                        "([objects.NAME] as in the packaged catalog), beside the packaged ones."),
    rig_file: Path | None = typer.Option(None, "--rig", help="Rig file (default: ./gripkit.toml)."),
    trials: int = params.option(settings.TRIALS, "--trials", "-n"),
    out: Path = typer.Option(Path("dataset"), "--out", "-o", help="Dataset folder."),
    seed: int | None = params.option(settings.SEED),
    resume: bool = typer.Option(False, "--resume", help="Continue an existing dataset (same protocol and rig)."),
    initial_width: float | None = params.option(PRESET_WIDTHS["initial_width_mm"], "--initial-width",
                                                given_default=None, lead=MEASURED),
    slip_width: float | None = params.option(PRESET_WIDTHS["slip_opening_mm"], "--slip-width", given_default=None,
                                             lead=MEASURED),
    protocol: Path | None = typer.Option(
        None, "--protocol", help="Protocol file (default: the built-in slippage routine)."
    ),
    materials: Path | None = typer.Option(None, "--materials", help="Material presets file (default: built-in)."),
    realtime: bool | None = typer.Option(
        None, "--realtime/--no-realtime", help="With --sim: pace the simulation to the wall clock. Default: on when "
        "a live viewer shows the collection (--display, --display-connect).", show_default=False,
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars or per-trial lines on stderr."),
    json_output: bool = typer.Option(False, "--json", help="Print the summary as one JSON object (no table)."),
    display: bool = typer.Option(False, "--display", help=DISPLAY_HELP),
    display_save: Path | None = typer.Option(None, "--display-save", help=DISPLAY_SAVE_HELP),
    display_connect: str | None = typer.Option(None, "--display-connect", help=DISPLAY_CONNECT_HELP),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --display-save file."),
) -> None:
    """Record labelled tactile image pairs with the four-sub-trial slippage routine."""
    from gripkit.collect.session import CollectionRequest, prepare, run_collection
    from gripkit.commands._collect_progress import CollectProgress, print_summary, summarise
    from gripkit.commands.view import display_target, work_display
    from gripkit.errors import UsageError
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.rig.assembly import open_rig, place_object_of, resolve_rig_file, slip_probe_of
    from gripkit.rig.config import load_rig_file
    from gripkit.view.live import CollectDisplay

    if catalog is not None and not sim:
        raise UsageError("--catalog needs --sim (it describes the simulated world)")
    params.check_flag(settings.TRIALS, trials)
    params.check_flag(settings.SEED, seed)
    params.check_flag(PRESET_WIDTHS["initial_width_mm"], initial_width, "--initial-width")
    params.check_flag(PRESET_WIDTHS["slip_opening_mm"], slip_width, "--slip-width")
    if (initial_width is None) != (slip_width is None):
        raise UsageError("give both --initial-width and --slip-width, or neither")
    request = CollectionRequest(
        material=material, out=out, trials=trials, seed=seed, resume=resume,
        initial_width_mm=initial_width, slip_opening_mm=slip_width,
        protocol_path=protocol, materials_path=materials,
    )
    prepared = prepare(request)
    protocol_used, preset = prepared
    view_target = display_target(display, display_save, display_connect, force=force)
    realtime = bool(display or display_connect) if realtime is None else realtime
    lift = None
    if not sim:
        from gripkit.rig.lift import LiftStep

        rig_file = resolve_rig_file(rig_file)
        config = load_rig_file(rig_file)  # a broken rig file is reported before the widths are asked for
        lift = LiftStep(config.lift)  # the simulated rig's world lifts the object itself
    if not sim and initial_width is None and material != "empty":
        request = _ask_measurements(request, preset)
    object_name = sim_object or preset.sim_object
    if sim_object is not None:
        from dataclasses import replace

        request = replace(request, sim_object=sim_object)  # trial.json names the object the world holds
    with stop_signals_as_interrupt(), open_rig(rig_file=rig_file, sim=sim, sim_object=object_name,
                                               realtime=realtime, seed=seed or 0, catalog=catalog) as rig:
        if lift is not None:  # after the devices are found, before anything moves
            lift.check_usable(interactive=sys.stdin.isatty())
        with CollectProgress(trials=trials, sub_trials=protocol_used.sub_trials, quiet=quiet or json_output,
                             pairs_per_sub_trial=protocol_used.pairs_per_sub_trial) as status, \
                work_display(rig, view_target, "gripkit collect", CollectDisplay) as view:
            # On the simulated rig the world puts the object back between the fingers before each grasp,
            # as the operator does: a dropped object would otherwise stay dropped for every later trial.
            place = place_object_of(rig)
            progress = status.update if view is None else _both(status.update, view.update)
            operator = _Operator(status) if not sim and sys.stdin.isatty() else None
            result = run_collection(rig, request, progress=progress, place_object=place, lift=lift,
                                    slip_probe=slip_probe_of(rig), prepared=prepared, review=operator)
    summaries = summarise(result.dataset, result.trials, status.warnings)
    if result.stopped:
        from gripkit.console import note
        from gripkit.dataset import DISCARDED

        kept = sum(s.status != DISCARDED for s in summaries)
        note(logging.getLogger("gripkit.collect"), f"stopped by the operator with {kept} of {trials} trial(s) kept; "
             f"record the rest with --resume --trials {trials - kept}")
    if json_output:
        import json

        typer.echo(json.dumps({"dataset": str(result.dataset), "seed": result.seed,
                               "trials": [s.to_json() for s in summaries]}, allow_nan=False))
    else:
        print_summary(summaries, result.dataset, result.seed)


class _Operator:
    """The operator's keep / discard / redo at the terminal (`_review.TerminalReview`), with the bars out of the
    way while asked, and the overall bar grown by a trial for each one to make up for."""

    def __init__(self, status) -> None:  # noqa: ANN001 - CollectProgress
        from gripkit.commands._review import TerminalReview

        self.status = status
        self.terminal = TerminalReview(pause=status.paused)

    def verdict(self, trial: str) -> Review:
        from gripkit.collect.session import Verdict

        said = self.terminal.verdict(trial)
        if said.verdict is not Verdict.KEEP:
            self.status.one_more_trial()
        return said

    def go_on(self, next_trial: str) -> bool:
        return self.terminal.go_on(next_trial)


def _both(first, second):  # noqa: ANN001, ANN202
    def progress(p) -> None:  # noqa: ANN001
        first(p)
        second(p)

    return progress


def _ask_measurements(request: CollectionRequest, preset: MaterialPreset) -> CollectionRequest:
    """On a real rig the two widths are measured by hand for each setup: ask, offering the preset."""
    from dataclasses import replace

    from gripkit.errors import UsageError

    if not sys.stdin.isatty():
        raise UsageError(
            "on a real rig give the hand-measured widths: --initial-width MM --slip-width MM "
            f"(preset for {request.material}: {preset.initial_width_mm} and {preset.slip_opening_mm} mm)"
        )
    initial = typer.prompt("Measured initial contact width (mm)", default=preset.initial_width_mm, type=float)
    slip = typer.prompt("Measured slippage opening (mm)", default=preset.slip_opening_mm, type=float)
    return replace(request, initial_width_mm=initial, slip_opening_mm=slip)
