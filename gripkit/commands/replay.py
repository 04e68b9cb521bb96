"""`gripkit replay TRIAL`: a recorded trial's sub-trials, a controller run over it, and a replay on a rig."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gripkit import params
from gripkit.figures.output import DPI

if TYPE_CHECKING:
    from gripkit.dataset import Trial
    from gripkit.replay import ReplayedFrame, RigReplayResult, SubTrialSummary, TrialPredictions

log = logging.getLogger(__name__)


def register(app: typer.Typer) -> None:
    """Add `replay` to the root app."""
    app.command("replay")(replay)


def replay(
    trial: str = typer.Argument(..., help="The trial: trial_012, 012 or 12.", show_default=False),
    dataset: Path = typer.Option(Path("dataset"), "--dataset", "-d", help="Dataset folder."),
    weights: Path | None = typer.Option(None, "--weights", "-w", help="Weights file (.npz) to run over the frames "
                                   "(default for a simulated trial: the shipped demo weights)."),
    plot: Path | None = typer.Option(None, "--plot", help="Draw openings, labels, slip, predictions, velocities, "
                                     "currents and frames to FILE (.png, .pdf or .svg)."),
    dpi: int = params.option(DPI, lead="With --plot: "),
    on_rig: bool = typer.Option(False, "--on-rig", help="Replay the recorded openings on the grippers."),
    sim: bool = typer.Option(False, "--sim", help="With --on-rig: the simulated rig."),
    sim_object: str | None = typer.Option(
        None, "--object", help="With --on-rig --sim: the catalog object (default: the trial's own)."
    ),
    rig_file: Path | None = typer.Option(None, "--rig", help="With --on-rig: rig file (default: ./gripkit.toml)."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="With --on-rig: folder for the fresh frames (default: ./replay/TRIAL)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON instead of a table."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --plot, and an earlier replay in --out."),
) -> None:
    """Summarise a recorded trial; optionally run a controller over it, plot it, or replay it on a rig."""
    from gripkit.dataset import open_dataset
    from gripkit.errors import UsageError
    from gripkit.figures.trial import plot_trial
    from gripkit.replay import check_replay_out_dir, check_replayable_on_rig, predict_over_trial, replay_summary

    if not on_rig:
        given = [name for name, value in (("--sim", sim), ("--object", sim_object), ("--rig", rig_file),
                                          ("--out", out)) if value]
        if given:
            raise UsageError(f"{given[0]} only applies to a replay on the rig: add --on-rig")
    if sim and rig_file is not None:
        raise UsageError("give --sim or --rig, not both")
    if sim_object is not None and not sim:
        raise UsageError("--object names a simulated object: add --sim")
    if plot is not None:
        _check_plot_path(plot, force, dpi)

    recorded = open_dataset(dataset).trial(trial)
    out = out or Path("replay") / recorded.name
    if on_rig:  # refuse what would fail on the rig before any frame is encoded
        check_replayable_on_rig(recorded)
        check_replay_out_dir(recorded, out, force=force)
        if sim and sim_object is None:
            sim_object = recorded.meta.get("sim_object")
            if not sim_object:
                raise UsageError(f"{recorded.name} was not recorded on the simulated rig: name one with --object")
    summary = replay_summary(recorded)
    if weights is not None:
        predictions = predict_over_trial(recorded, weights)
    elif recorded.meta.get("sim_object") and not on_rig:
        predictions = _demo_predictions(recorded)
    else:
        predictions = None
    rig_result = _replay_on_rig(recorded, sim, sim_object, rig_file, out, force) if on_rig else None
    if plot is not None:
        plot_trial(recorded, plot, predictions=predictions, rig_result=rig_result, dpi=dpi)

    if as_json:
        document = {
            "trial": recorded.name,
            "dataset": str(dataset),
            "material": recorded.material,
            "status": recorded.status,
            "sub_trials": [s.to_json() for s in summary],
            "predictions": predictions.to_json() if predictions else None,
            "on_rig": rig_result.to_json() if rig_result else None,
            "plot": str(plot) if plot else None,
        }
        typer.echo(json.dumps(document, indent=2, allow_nan=False))
        return
    _print(recorded, summary, predictions, rig_result, plot)


def _demo_predictions(recorded: Trial) -> TrialPredictions | None:
    """A trial recorded on the simulated rig is run through the shipped demo weights when none are given (a
    trial from a real rig is not: they were trained on simulated frames). They are an extra here, so a trial
    they cannot run over is still summarised, with a warning."""
    from gripkit.commands._flags import with_flags
    from gripkit.control.bundle.shipped import announce_demo, demo_weights_path
    from gripkit.control.defaults import ControllerKind
    from gripkit.errors import GripkitError
    from gripkit.replay import predict_over_trial

    path = demo_weights_path(ControllerKind.TWO_AGENT)  # the simulated rig always has both agents
    announce_demo([ControllerKind.TWO_AGENT])
    try:
        return predict_over_trial(recorded, path)
    except GripkitError as exc:
        log.warning(f"the demo weights did not run over {recorded.name}: {with_flags(exc)}")
        return None


def _check_plot_path(plot: Path, force: bool, dpi: int) -> None:
    """Refuse a --plot that could not be written before any frame is encoded or any gripper moves."""
    from gripkit.commands._outputs import check_dpi, check_plot_file

    check_dpi(dpi)
    check_plot_file(plot, "--plot", force=force)


def _replay_on_rig(
    recorded: Trial, sim: bool, sim_object: str | None, rig_file: Path | None, out: Path, force: bool
) -> RigReplayResult:
    """Open the rig asked for (never a silent fallback to simulation), replay, and close it."""
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.replay import replay_on_rig
    from gripkit.rig.assembly import open_rig

    with stop_signals_as_interrupt(), open_rig(rig_file=rig_file, sim=sim, sim_object=sim_object) as rig:
        rig.check_ready()
        with _Progress() as display:
            return replay_on_rig(recorded, rig, out, progress=display.update, force=force)


class _Progress:
    """A live bar on a terminal's stderr (a real rig replays about one frame a second); silent otherwise."""

    def __init__(self) -> None:
        self._bar = None
        self._task = None

    def __enter__(self) -> _Progress:
        from gripkit.console import live_display

        if live_display():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            self._bar = Progress(TextColumn("replaying"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[info]}"), console=Console(stderr=True))
            self._bar.start()
        return self

    def update(self, done: int, total: int, frame: ReplayedFrame) -> None:
        if self._bar is None:
            return
        info = (
            f"sub {frame.sub_trial} frame {frame.frame}  openings {frame.opening_mm[0]:6.2f} / "
            f"{frame.opening_mm[1]:6.2f} mm"
        )
        if self._task is None:
            self._task = self._bar.add_task("replay", total=total, info=info)
        self._bar.update(self._task, completed=done, info=info)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()


def _print(
    recorded: Trial,
    summary: list[SubTrialSummary],
    predictions: TrialPredictions | None,
    rig_result: RigReplayResult | None,
    plot: Path | None,
) -> None:
    from rich.console import Console
    from rich.table import Table

    from gripkit.control.defaults import ControllerKind

    errors = {row["sub_trial"]: row["mean_abs_error_mm"] for row in predictions.per_sub_trial()} if predictions else {}
    agents = recorded.dataset.agents
    who = "agent 1 / agent 2" if agents == 2 else "agent 1 (one sensor)"
    table = Table(
        title=f"{recorded.name}  {recorded.material}  ({recorded.status})",
        caption=f"a / b: {who}; label: the sub-trial's slippage opening (targets of empty: opening -1.5 mm); "
        "Δt: sensor frame spacing median / max; dropped: counter gaps" + ("; |err|: mean |target - label|"
                                                                           if predictions else ""),
    )
    openings = [f"opening {a} mm" for a in range(1, agents + 1)]
    names = ["sub", "active", "status", "pairs", "label mm", *openings, "slip", "Δt ms", "dropped"]
    for name in names + (["|err| mm"] if predictions else []):
        table.add_column(name, justify="left" if name == "status" else "right", no_wrap=True)
    for s in summary:
        ranges = [f"{r[0]:.2f}..{r[1]:.2f}" if r else "-" for r in s.opening_range_mm or (None,) * agents]
        cells = [
            str(s.index),
            str(s.active_agent or "-"),
            s.status,
            str(s.pairs),
            _pair(s.label_mm),
            *ranges,
            " / ".join(str(n) for n in s.slip_frames),
            "-" if s.frame_spacing_median_s is None
            else f"{1e3 * s.frame_spacing_median_s:.0f} / {1e3 * s.frame_spacing_max_s:.0f}",
            " / ".join("-" if n is None else str(n) for n in s.dropped_frames),
        ]
        if predictions:
            cells.append(_pair(errors.get(s.index)))
        table.add_row(*cells)
    console = Console(width=max(Console().width, 132))
    console.print(table)
    say = lambda text: console.print(text, soft_wrap=True, highlight=False, markup=False)  # noqa: E731
    if predictions:
        if predictions.kind == ControllerKind.TWO_AGENT:
            fed = "fed " + ", ".join(f"agent {a}" for a in predictions.agent_order) + " in the bundle's order"
        else:
            fed = "run on each gripper alone"
        say(f"controller {predictions.kind} from {predictions.weights} ({fed}); target = last planned opening p_N")
        for note in predictions.notes:
            say(f"note: {note}")
    if rig_result:
        stats = rig_result.stats()
        kind = "simulated" if rig_result.simulated else "real"
        say(
            f"replayed {stats['frames']} frames on the {kind} rig: |opening error| max "
            f"{_pair(stats['max_abs_opening_error_mm'])} mm, pixel difference mean "
            f"{_pair(stats['mean_pixel_difference'])}; fresh frames in {rig_result.out_dir}"
        )
        for note in rig_result.notes:
            say(f"note: {note}")
    if plot:
        say(f"plot written to {plot}")


def _pair(values: tuple[float, float] | list[float | None] | None) -> str:
    if not values:
        return "-"
    return " / ".join("-" if v is None else f"{v:.2f}" for v in values)
