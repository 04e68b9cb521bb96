"""`gripkit dataset info|validate|pack DIR`: summarise, check and pack a recorded dataset folder;
`gripkit dataset export DIR --format lerobot|robomimic --out PATH`: the dataset in another stack's format;
`gripkit dataset import-letac SRC --out DIR`: the LeTac-MPC dataset's real frames as a one-sensor dataset."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import typer

from gripkit import params
from gripkit.commands._bars import counting_bar
from gripkit.commands._flags import add_flags
from gripkit.commands.dataset_view import register as register_view
from gripkit.export.formats import ExportFormat
from gripkit.train.settings import TrainConfig

EXPORT_VAL_FRACTION = replace(
    params.spec_of(TrainConfig, "val_fraction"), low=0.0, high=0.9,
    help="robomimic: the share of trials in mask/valid (whole trials, at least one of two or more), as in train.",
)
"""The split of training, with its default; an export may have no validation trials (0), training may not."""
EXPORT_SEED = replace(params.spec_of(TrainConfig, "seed"),
                      help="robomimic: the seed that draws the validation trials.")
"""Training's seed, its default and range (both draw the validation trials with `dataset.split.split_by_trial`)."""

_DIR = typer.Argument(..., help="The dataset folder (the --out of `gripkit collect`).", show_default=False)
_JSON = typer.Option(False, "--json", help="Print machine-readable JSON instead of text.")


@contextmanager
def _stopped_cleanly(message: str) -> Iterator[None]:
    """Ctrl-C, SIGTERM or SIGHUP stop the block at once (the code inside removes its temporary files) and
    end the command with exit 130 and `message`."""
    from gripkit.errors import Interrupted
    from gripkit.interrupts import stop_signals_as_interrupt

    try:
        with stop_signals_as_interrupt():
            yield
    except KeyboardInterrupt:
        raise Interrupted(message) from None


def register(app: typer.Typer) -> None:
    """Add the `dataset` command group to the root app."""
    group = typer.Typer(
        name="dataset", help="Inspect, check and pack a recorded dataset folder.", no_args_is_help=True
    )
    group.command("info")(info)
    group.command("validate")(validate)
    group.command("pack")(pack)
    group.command("export")(export)
    group.command("import-letac")(import_letac)
    register_view(group)
    app.add_typer(group, name="dataset")


def info(folder: Path = _DIR, as_json: bool = _JSON) -> None:
    """Trials per material and status, sub-trials, pairs and size of a dataset."""
    from rich.console import Console
    from rich.table import Table

    from gripkit.dataset import open_dataset
    from gripkit.dataset.reader import LABELS_NOTE_SETTINGS

    with _stopped_cleanly(f"reading {folder} stopped by the user"):
        summary = open_dataset(folder).info()
    summary["labels"] = add_flags(summary["labels"], LABELS_NOTE_SETTINGS)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    table = Table(title=f"{folder}  ({summary['trials']} trials)")
    table.add_column("material")
    for status in ("complete", "interrupted", "in_progress"):
        table.add_column(status, justify="right")
    for material, counts in sorted(summary["materials"].items()):
        table.add_row(material, *(str(counts.get(s, 0)) for s in ("complete", "interrupted", "in_progress")))
    console = Console()
    console.print(table)
    protocol = summary["protocol"]
    subs, pairs = summary["sub_trials"], summary["pairs"]
    say = lambda text: console.print(text, soft_wrap=True, highlight=False, markup=False)  # noqa: E731
    say(f"format    {summary['format']} version {summary['version']}")
    say(f"labels    {summary['labels']}")
    if summary["source"]:
        say(f"source    {summary['source']} (no protocol, timestamps, counters or reference frames)")
    else:
        say(f"protocol  {protocol['name']} v{protocol['version']} (sha256 {str(protocol['sha256'])[:12]})")
    for agent in summary["agents"]:
        size = agent["sensor_frame_size"]
        frames = f" ({size[0]}x{size[1]})" if isinstance(size, list) and len(size) == 2 else ""
        say(
            f"agent {agent['agent']}   gripper {agent['gripper_model']} {agent['gripper_serial']}, "
            f"sensor {agent['sensor_serial']}{frames}"
        )
    say(f"rig       {'simulated' if summary['simulated'] else 'real'}, created {summary['created']}")
    console.print(f"sub-trials {subs['complete']} complete, {subs['interrupted']} interrupted")
    console.print(f"pairs     {pairs['complete']} complete, {pairs['interrupted']} interrupted")
    console.print(f"size      {summary['bytes'] / 1e6:.1f} MB")


def validate(
    folder: Path = _DIR,
    as_json: bool = _JSON,
    verbose: bool = typer.Option(
        False, "--verbose", "-v", help="Also list the notes (interrupted data, grasps that cannot be confirmed)."
    ),
) -> None:
    """Check every file and label against the layout and the protocol; exit 1 if anything is inconsistent."""
    from gripkit.dataset.validate import check_dataset

    with counting_bar("checking images", quiet=as_json) as progress, \
            _stopped_cleanly(f"validation of {folder} stopped by the user"):
        report = check_dataset(folder, progress=progress)
    counts = (
        f"{report.trials} trials, {report.sub_trials} sub-trials, {report.pairs} pairs, "
        f"{report.images} images checked"
    )
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "ok": report.ok,
                    "problems": [{"path": p.path, "what": add_flags(p.what, p.settings)} for p in report.problems],
                    "notes": [{"path": n.path, "what": add_flags(n.what, n.settings)} for n in report.notes],
                    "trials": report.trials,
                    "sub_trials": report.sub_trials,
                    "pairs": report.pairs,
                    "images": report.images,
                },
                indent=2,
            )
        )
    else:
        for problem in report.problems:
            typer.echo(f"{folder / problem.path}: {add_flags(problem.what, problem.settings)}")
        if verbose:
            for note in report.notes:
                typer.echo(f"note: {folder / note.path}: {add_flags(note.what, note.settings)}")
        notes = f"; {len(report.notes)} note(s)" if report.notes else ""
        hint = " (-v lists them)" if report.notes and not verbose else ""
        verdict = "ok" if report.ok else f"{len(report.problems)} problem(s)"
        typer.echo(f"{verdict}: {counts}{notes}{hint}")
    if not report.ok:
        raise typer.Exit(1)


def pack(
    folder: Path = _DIR,
    out: Path | None = typer.Option(None, "--out", "-o", help="The HDF5 file to write (default: DIR.h5 beside DIR)."),
    include_interrupted: bool = typer.Option(
        False, "--include-interrupted", help="Also pack interrupted sub-trials (marked in /index/interrupted)."
    ),
    as_json: bool = _JSON,
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out."),
) -> None:
    """Pack a validated dataset into one HDF5 file for training (chunked, lossless, all metadata)."""
    import h5py

    from gripkit.commands._outputs import check_output_file
    from gripkit.dataset.pack import pack_dataset

    target = out if out is not None else folder.resolve().parent / f"{folder.resolve().name}.h5"
    check_output_file(target, "--out", force=force)
    with counting_bar("packing trials", quiet=as_json) as progress, \
            _stopped_cleanly(f"packing stopped by the user; nothing written at {target}"):
        written = pack_dataset(folder, target, include_interrupted=include_interrupted, progress=progress,
                               force=force)
    with h5py.File(written, "r") as h5:
        pairs = int(h5["index/frame"].shape[0])
        trials = len(h5["trials"])
    size = written.stat().st_size
    if as_json:
        typer.echo(json.dumps({"out": str(written), "trials": trials, "pairs": pairs, "bytes": size}))
    else:
        typer.echo(f"packed {pairs} pairs of {trials} trials into {written} ({size / 1e6:.1f} MB)")


def export(
    folder: Path = _DIR,
    fmt: ExportFormat = typer.Option(..., "--format", "-f", help="lerobot: a LeRobotDataset v3.0 folder (needs "
                                     "the export extra); robomimic: one HDF5 file.", show_default=False),
    out: Path = typer.Option(..., "--out", "-o", help="The folder (lerobot) or file (robomimic) to create.",
                             show_default=False),
    val_fraction: float = params.option(EXPORT_VAL_FRACTION),
    old_valid_fraction: float | None = typer.Option(None, "--valid-fraction", hidden=True,
                                                    help="Old name of --val-fraction."),
    seed: int = params.option(EXPORT_SEED),
    force: bool = typer.Option(False, "--force", help="Replace an existing --out (only once the export is complete)."),
    as_json: bool = _JSON,
) -> None:
    """Export the complete sub-trials, one episode each, for LeRobot or robomimic (images lossless)."""
    from gripkit.commands._outputs import check_output_file
    from gripkit.export.staging import check_output_folder

    if old_valid_fraction is not None:
        logging.getLogger("gripkit.export").warning(
            "--valid-fraction is now --val-fraction (the name train uses); the old name goes in the next release")
        val_fraction = old_valid_fraction
    params.check_flag(EXPORT_VAL_FRACTION, val_fraction)
    params.check_flag(EXPORT_SEED, seed)
    with _stopped_cleanly(f"export stopped by the user; nothing written at {out}"):
        if fmt is ExportFormat.LEROBOT:
            from gripkit.export.lerobot import export_lerobot

            check_output_folder(out, "--out", force=force)
            written = export_lerobot(folder, out, force=force)
        else:
            from gripkit.export.robomimic import export_robomimic

            check_output_file(out, "--out", force=force)
            written = export_robomimic(folder, out, valid_fraction=val_fraction, seed=seed, force=force)
    if as_json:
        typer.echo(json.dumps({"format": fmt.value, **written.to_json()}))
        return
    split = "" if written.split is None else f", {written.split[0]} train / {written.split[1]} valid"
    typer.echo(f"exported {written.episodes} episodes ({written.frames} frames{split}) of {folder} as {fmt.value} "
               f"into {written.out}")


def import_letac(
    src: Path = typer.Argument(
        ..., help="The LeTac-MPC dataset folder (material folders of tr_<t>_dp_<k>_… folders).", show_default=False
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The dataset folder to create.", show_default=False),
    force: bool = typer.Option(
        False, "--force", help="Replace --out if it is a gripkit dataset (only once the new one is complete)."
    ),
    as_json: bool = _JSON,
) -> None:
    """Convert the LeTac-MPC dataset into a one-sensor gripkit dataset (same pixels, lossless PNG)."""

    from gripkit.collect.letac.importer import import_letac as run

    with counting_bar("importing", quiet=as_json) as progress, \
            _stopped_cleanly(f"import stopped by the user; nothing written at {out}"):
        summary = run(src, out, force=force, progress=progress)
    if as_json:
        typer.echo(json.dumps(summary.to_json()))
        return
    width, height = summary.frame_size
    skipped = len(summary.skipped_unlabelled)
    typer.echo(
        f"imported {summary.trials} trials ({summary.sub_trials} sub-trials, {summary.frames} frames, "
        f"{width}x{height}) from {src} into {summary.out} in {summary.seconds:.1f} s: {summary.labelled_trials} "
        f"labelled, {summary.empty_trials} empty (targets: opening -1.5 mm); {skipped} unlabelled trial(s) "
        f"skipped; labels from {summary.labels_from}"
    )
