"""`gripkit evaluate --sim`: the paper's Table III on the simulated rig (objects × controllers × runs).

A thin shell over `gripkit.evaluate`: everything is checked (names, weights, output files) before the first run
starts; Ctrl-C keeps and writes what finished, then exits 130.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import typer

from gripkit import params
from gripkit.control.defaults import CONTROLLERS, GRASP_TIMEOUT, HOLD
from gripkit.evaluate.defaults import DEFAULT_OBJECTS, JOBS, RUNS, SEED, VARY
from gripkit.sim.latency import FRAME_LATENCY_MS

DEFAULT_OBJECT_LIST = ",".join(DEFAULT_OBJECTS)
DEFAULT_CONTROLLER_LIST = ",".join(CONTROLLERS)
SETTING_OPTIONS = {"hold_s": "--hold", "grasp_timeout_s": "--grasp-timeout"}
"""The options whose name is not the evaluation setting's (the others are `params.flag(name)`)."""


def register(app: typer.Typer) -> None:
    """Add `evaluate` to the root app."""
    app.command("evaluate")(evaluate)


def evaluate(
    sim: bool = typer.Option(True, "--sim", hidden=True, help="Evaluate on the simulated rig (the only rig whose "
                             "world can judge slip, drops and damage; accepted, not needed)."),
    objects: str = typer.Option(DEFAULT_OBJECT_LIST, "--objects", help="Catalog objects, comma-separated (default: "
                                "the paper's five test objects)."),
    controllers: str = typer.Option(DEFAULT_CONTROLLER_LIST, "--controllers", help="Controllers, comma-separated."),
    runs: int = params.option(RUNS),
    weights: Path | None = typer.Option(None, "--weights", "-w", help="Two-agent weights for two-agent (default: "
                                        "the shipped demo weights, trained on simulated frames)."),
    single_weights: Path | None = typer.Option(None, "--single-weights", help="Single-agent weights for single "
                                               "(default: the shipped demo weights)."),
    seed: int = params.option(SEED),
    jobs: int = params.option(JOBS, "--jobs", "-j"),
    vary: str = params.option(VARY),
    hold: float = params.option(HOLD, "--hold"),
    grasp_timeout: float = params.option(GRASP_TIMEOUT, "--grasp-timeout"),
    frame_latency_ms: float = params.option(FRAME_LATENCY_MS),
    markdown_file: Path | None = typer.Option(None, "--markdown", help="Also write the tables as markdown here."),
    traces_file: Path | None = typer.Option(None, "--traces", help="Write both grippers' opening traces per object "
                                            "(the paper's Fig. 4) as a PNG here."),
    catalog: Path | None = typer.Option(None, "--catalog", help="A TOML file of your own objects ([objects.NAME] as "
                                        "in the packaged catalog), evaluated beside the packaged ones."),
    no_box: bool = typer.Option(False, "--no-box", help="Learned controllers: no plan box around first touch (what "
                                "was learned alone, bounded by the grippers' limits)."),
    logs: Path | None = typer.Option(None, "--logs", help="Write each run's tick log into this folder (made if "
                                     "missing), named object-controller-run.jsonl: `gripkit plot` draws one."),
    json_output: bool = typer.Option(False, "--json", help="Print the whole result as JSON on stdout (no table)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing --markdown / --traces files."),
) -> None:
    """Grasp-and-hold runs of each controller on each object on the simulated rig; success by the world's truth."""
    from gripkit.control.bundle.shipped import announce_demo, demo_weights_path
    from gripkit.control.defaults import LEARNED, ControllerKind
    from gripkit.errors import Interrupted
    from gripkit.evaluate.plan import (
        Settings,
        check_weights,
        make_specs,
        parse_controllers,
        parse_names,
    )
    from gripkit.sim.catalog import catalog_for
    from gripkit.sim.variation import parse_vary

    for name, value in (("runs", runs), ("jobs", jobs), ("seed", seed), ("hold_s", hold),
                        ("grasp_timeout_s", grasp_timeout), ("frame_latency_ms", frame_latency_ms)):
        params.check_flag(params.spec_of(Settings, name), value, SETTING_OPTIONS.get(name))  # before anything loads
    from gripkit.commands._names import object_names

    objects = object_names(objects, catalog)
    catalog_names = [name for name, obj in catalog_for(catalog).objects.items() if not obj.is_empty]
    chosen = parse_controllers(controllers)
    given = {ControllerKind.TWO_AGENT: weights, ControllerKind.SINGLE: single_weights}
    demo = [kind for kind in LEARNED if kind in chosen and given[kind] is None]
    given.update({kind: demo_weights_path(kind) for kind in demo})
    settings = Settings(
        objects=parse_names(objects, catalog_names, "object"),
        controllers=chosen,
        runs=runs, seed=seed, parts=parse_vary(vary), hold_s=hold, grasp_timeout_s=grasp_timeout, jobs=jobs,
        weights=check_weights(chosen, given), frame_latency_ms=frame_latency_ms,
        plan_box=not no_box, catalog_path=None if catalog is None else str(catalog),
        logs_dir=None if logs is None else str(logs),
    )
    outputs = [p for p in (markdown_file, traces_file) if p is not None]
    _check_outputs(outputs, traces_file, force)
    if demo:
        announce_demo(demo)
    specs = make_specs(settings)
    if logs is not None:
        _check_logs(logs, specs, force)
    wall = time.perf_counter()
    batch = _run(specs, settings.jobs)
    wall_s = time.perf_counter() - wall
    _write(settings, batch, len(specs), wall_s, markdown_file, traces_file, json_output)
    if batch.interrupted:  # one line, which names what was written
        kept = [*map(str, outputs), *([f"tick logs in {logs}"] if logs is not None else [])]
        raise Interrupted(f"interrupted: {batch.stopped_by}; {len(batch.results)} of {len(specs)} runs finished "
                          "and were kept" + (f" (written to {', '.join(kept)})" if kept else ""))
    _name_written(outputs, logs, batch)


def _check_outputs(paths: list[Path], traces_file: Path | None, force: bool) -> None:
    from gripkit.errors import UsageError

    if traces_file is not None and traces_file.suffix.lower() != ".png":
        raise UsageError(f"--traces must be a .png file, got {traces_file}")
    if traces_file is not None and importlib.util.find_spec("matplotlib") is None:
        raise UsageError("--traces draws with matplotlib, which is not installed: pip install 'gripkit[plot]'")
    if len(set(paths)) != len(paths):
        raise UsageError("--markdown and --traces name the same file")
    for path in paths:
        if path.is_dir():
            raise UsageError(f"{path} is a folder, not a file")
        if path.exists() and not force:
            raise UsageError(f"{path} exists; pass --force to overwrite it")
        if not path.parent.is_dir():
            raise UsageError(f"cannot write {path}: folder {path.parent} does not exist")


def _check_logs(folder: Path, specs, force: bool) -> None:  # noqa: ANN001 - RunSpec list
    """The logs' folder: made if missing (its parent must exist); logs an earlier evaluation left there are
    overwritten only with --force."""
    from gripkit.errors import UsageError

    if folder.exists() and not folder.is_dir():
        raise UsageError(f"--logs {folder} is a file, not a folder")
    if not folder.parent.is_dir():
        raise UsageError(f"cannot write --logs {folder}: folder {folder.parent} does not exist")
    taken = [spec.log_name for spec in specs if (folder / spec.log_name).exists()]
    if taken and not force:
        raise UsageError(f"--logs {folder} already holds {taken[0]}" + (f" and {len(taken) - 1} more" if len(taken) > 1
                         else "") + "; pass --force to overwrite them")
    folder.mkdir(exist_ok=True)
    for name in taken:
        (folder / name).unlink()


def _name_written(outputs: list[Path], logs: Path | None, batch) -> None:  # noqa: ANN001 - Batch
    """The files this evaluation wrote, one line each on stderr (results stay on stdout)."""
    import logging

    from gripkit.console import note

    log = logging.getLogger("gripkit.evaluate")
    for path in outputs:
        note(log, f"wrote {path}")
    if logs is not None:
        written = sum(1 for r in batch.results if r.spec.log_path and Path(r.spec.log_path).exists())
        note(log, f"wrote {written} tick logs into {logs} (gripkit plot {logs}/NAME.jsonl draws one)")


def _run(specs, jobs: int):  # noqa: ANN001, ANN202 - RunSpec list → Batch (imported lazily)
    from gripkit.commands._bars import counting_bar
    from gripkit.evaluate.pool import run_all

    with counting_bar(f"{len(specs)} runs on {jobs} processes") as progress:
        if progress is None:
            return run_all(specs, jobs=jobs)
        finished: list[object] = []

        def count(result: object) -> None:
            finished.append(result)
            progress(len(finished), len(specs))

        return run_all(specs, jobs=jobs, on_result=count)


def _write(settings, batch, planned: int, wall_s: float, markdown_file: Path | None,  # noqa: ANN001
           traces_file: Path | None, json_output: bool) -> None:
    import json

    from gripkit.errors import DataError
    from gripkit.evaluate.report import evaluation_json
    from gripkit.evaluate.table import Summary, markdown, print_table
    from gripkit.evaluate.traces import write_traces

    summary = Summary(batch.results, settings.objects, settings.controllers)
    try:
        if markdown_file is not None:
            markdown_file.write_text(markdown(summary, settings.describe()), encoding="utf-8")
        if traces_file is not None:
            write_traces(batch.results, settings.objects, settings.controllers, traces_file)
    except OSError as exc:
        raise DataError(f"cannot write {exc.filename or 'an output file'}: {exc.strerror or exc}") from None
    if json_output:
        report = evaluation_json(settings, batch.results, interrupted=batch.interrupted, planned=planned, wall_s=wall_s)
        from gripkit.files.jsonsafe import finite_or_null

        typer.echo(json.dumps(finite_or_null(report), allow_nan=False))
    else:
        print_table(summary, f"gripkit evaluate: {len(batch.results)} of {planned} runs, {wall_s:.0f} s wall")
