"""`gripkit train`: learn the encoder and the MPC from datasets into a run folder (needs torch).

The training options are not written here: they are built from the settings' declaration
(`gripkit.train.settings.TrainConfig`), each with its one name, default, range and help. An option given on
the command line overrides `--config FILE`, which overrides the defaults; `--resume DIR` continues DIR's run
with its own configuration (only epochs, early stopping, device and threads may change).
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import logging
from pathlib import Path
from typing import Any

import typer

from gripkit import params
from gripkit.console import live_display
from gripkit.train import settings

INSTALL_HINT = "pip install 'gripkit[train]'"
REPEAT_WITH = "gripkit train --config config.toml --out NEW_RUN (options given there override these)"
"""How a run's saved config.toml says to repeat it."""
log = logging.getLogger("gripkit.train")


def register(app: typer.Typer) -> None:
    """Add `train` to the root app."""
    app.command("train")(train)


def _train(
    data: list[Path] | None,
    out: Path | None,
    resume: Path | None,
    config_file: Path | None,
    force: bool,
    cache: Path | None,
    json_output: bool,
    **given: Any,
) -> None:
    """Train the tactile encoder and the MPC (Sec. III-B of the paper) into a run folder."""
    from gripkit.errors import GripkitError, Interrupted, UsageError

    try:  # gripkit.train's trainer is the one package that imports torch
        from gripkit.train.device import resolve_device
        from gripkit.train.export import export
        from gripkit.train.trainer import train as run_training
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] != "torch":
            raise
        raise UsageError(f"gripkit train needs the training extra (torch): {INSTALL_HINT}") from None
    from gripkit.commands._train_progress import TrainProgress
    from gripkit.interrupts import stop_signals_as_interrupt
    from gripkit.train.config_file import config_text
    from gripkit.train.metrics import summary_lines, verdict
    from gripkit.train.run_folder import ABANDON_SETTINGS, claim_new, claim_resume

    config, datasets = _configuration(data, out, resume, config_file, force, given)
    resolve_device(config.device)  # `--device cuda` without one: refused before any folder is touched
    claim = claim_resume(resume) if resume is not None else claim_new(out, force=force)  # type: ignore[arg-type]
    work = claim.work
    text = config_text(config, [str(d.resolve()) for d in datasets], repeat_with=REPEAT_WITH)
    # a new run's configuration is written first; a resumed run's is rewritten with its first new epoch
    run_log = _Log(work.log, append=resume is not None,
                   first=None if resume is None else lambda: _write_atomic(work.config, text))
    progress = TrainProgress(live=live_display(json_output), early_stop=config.early_stop)
    try:
        with stop_signals_as_interrupt(), run_log, progress:
            if resume is None:
                _write_atomic(work.config, text)
            run = run_training(datasets, config, checkpoints=work.checkpoints, log=run_log, resume=resume is not None,
                               cache_dir=cache, progress=progress.update)
            _, difference = export(run, work.weights)
            plot = _plot(run, work.plot)
            judged = verdict(run.metrics)
            run_log({"type": "result", "weights": str(claim.target.weights), "exported_epoch": run.exported_epoch,
                     "validation": run.metrics, "verdict": judged.to_json()})
    except KeyboardInterrupt:
        where = claim.abandon() or "no epoch had finished"
        raise Interrupted(f"training stopped by the user; no bundle written; {where}",
                          settings=ABANDON_SETTINGS) from None
    except GripkitError as exc:
        where = claim.abandon()
        if isinstance(exc, UsageError) and not claim.replacing:
            where = None  # refused input: nothing of the folder was touched, so nothing to say about it
        reworded = type(exc)(f"{exc}; {where}" if where else str(exc))
        reworded.settings = (*exc.settings, *ABANDON_SETTINGS)  # the flags the CLI adds to the line
        raise reworded from None
    except BaseException:
        claim.abandon()
        raise
    folder = claim.finish()
    weights = folder.weights
    summary = {
        "weights": str(weights), "run": str(folder.path), "config": str(folder.config), "kind": config.kind,
        "backbone": config.backbone, "epochs": len(run.history), "exported_epoch": run.exported_epoch,
        "stopped_early": run.stopped_early, "device": run.device,
        "samples": {"train": len(run.train), "validation": len(run.val)}, "split": run.split.rule,
        "validation": run.metrics, "verdict": judged.to_json(), "log": str(folder.log),
        "plot": None if plot is None else str(folder.plot), "checkpoints": str(folder.checkpoints),
        "onnx_max_difference": difference,
    }
    if json_output:
        typer.echo(json.dumps(summary, allow_nan=False))
    else:
        for line in summary_lines(run.metrics):
            typer.echo(line)
        typer.echo(judged.line())
        stopped = ", stopped early" if run.stopped_early else ""
        typer.echo(
            f"wrote {config.kind} weights to {weights} (epoch {run.exported_epoch} of {len(run.history)}{stopped}, "
            f"{run.device.get('type', '?')}); the run folder {folder.path} holds its config.toml, train.jsonl, "
            "loss.png and checkpoints"
        )
    warning = judged.warning()
    if warning is not None:  # last, where a person looks: the model is no better than a naive guess somewhere
        log.warning(warning)


def _configuration(
    data: list[Path] | None, out: Path | None, resume: Path | None, config_file: Path | None, force: bool,
    given: dict[str, Any],
) -> tuple[settings.TrainConfig, list[Path]]:
    """The run's settings and datasets: defaults < --config FILE < the command line; or --resume DIR's own."""
    from gripkit.errors import UsageError
    from gripkit.train.config_file import read_config
    from gripkit.train.run_folder import CONFIG

    given = {k: v for k, v in given.items() if v is not None}
    if (out is None) == (resume is None):
        raise UsageError("give --out DIR for a new run, or --resume DIR to continue one (not both)")
    if resume is not None:
        if force or config_file is not None:
            raise UsageError("--resume continues a run with its own configuration: no --force or --config with it")
        if not (resume / CONFIG).is_file():
            raise UsageError(f"--resume {resume}: not a training run's folder (no {CONFIG})")
        base, stored = read_config(resume / CONFIG)
        candidate = settings.TrainConfig(**{**base, **given})
        params.check_group(candidate)  # a bad value is named by its flag before it is compared
        theirs, mine = settings.TrainConfig(**base).identity(), candidate.identity()
        changed = next((name for name in theirs if theirs[name] != mine[name]), None)
        if changed is not None:
            raise UsageError(
                f"--resume {resume}: its run has {settings.flag(changed)} {theirs[changed]!r}, not {mine[changed]!r}: "
                "that would be another run (start one with --out)"
            )
        if data and [p.resolve() for p in data] != [p.resolve() for p in stored]:
            raise UsageError(
                f"--resume {resume}: its run trains on {', '.join(map(str, stored))}, not {', '.join(map(str, data))}"
            )
        datasets = list(stored) if not data else list(data)
        values = {**base, **given}
    else:
        try:
            base, stored = read_config(config_file) if config_file is not None else ({}, [])
        except UsageError as exc:
            exc.settings = (*exc.settings, "config file")  # given as --config (a resumed run's own file is not)
            raise
        datasets = list(data) if data else stored
        values = {**base, **given}
    if not datasets:
        raise UsageError("no dataset given: name one or more dataset folders or .h5 packs (or a --config with some)")
    config = settings.TrainConfig(**values)
    params.check_group(config)  # each bad value named by its flag (the trainer checks again in the settings' words)
    return config, datasets


def _write_atomic(path: Path, text: str) -> None:
    from gripkit.files.atomic import write_text

    write_text(path, text, overwrite=True)


class _Log:
    """JSON lines, one per epoch, flushed as written; the file is made by the first record (a run that fails
    before its first epoch leaves none behind), and `first` runs then (a resumed run's new config.toml)."""

    def __init__(self, path: Path, *, append: bool, first: Any = None) -> None:
        self.path = path
        self.append = append
        self._first = first
        self._handle = None

    def __enter__(self) -> _Log:
        return self

    def __call__(self, record: dict[str, Any]) -> None:
        from gripkit.errors import DataError

        try:
            if self._handle is None:
                if self._first is not None:
                    self._first()
                self._handle = open(self.path, "a" if self.append else "w", encoding="utf-8")  # noqa: SIM115
            self._handle.write(json.dumps(record, allow_nan=False) + "\n")
            self._handle.flush()
        except (OSError, ValueError) as exc:
            raise DataError(f"cannot write training log {self.path}: {getattr(exc, 'strerror', None) or exc}") from None

    def __exit__(self, *exc: object) -> None:
        if self._handle is not None:
            self._handle.close()


def _plot(run, path: Path) -> Path | None:  # noqa: ANN001
    if importlib.util.find_spec("matplotlib") is None:
        log.warning(f"no loss plot written (matplotlib is missing: {INSTALL_HINT})")
        return None
    from gripkit.train.plot import plot_history

    return plot_history(run.history, path, title=f"gripkit train: {run.config.kind}, {run.config.backbone}")


# ---------------------------------------------------------------- the command's signature, built from the settings
_FIXED = [
    ("data", list[Path] | None, typer.Argument(
        None, help="Dataset folders or .h5 packs (recorded on one rig); with --resume or --config, optional.",
        show_default=False)),
    ("out", Path | None, typer.Option(
        None, "--out", "-o", help="Run folder to create: weights.npz, config.toml, train.jsonl, loss.png, "
        "checkpoints/.", show_default=False)),
    ("resume", Path | None, typer.Option(
        None, "--resume", help="Continue the run in this folder (with its own config.toml).", show_default=False)),
    ("config_file", Path | None, typer.Option(
        None, "--config", help="Settings from a TOML file (a run's config.toml repeats it); options override.",
        show_default=False)),
    ("force", bool, typer.Option(
        False, "--force", help="Replace the run in --out, once the new run has finished (not before).")),
    ("cache", Path | None, typer.Option(
        None, "--cache", help="Feature cache of frozen backbones (~/.cache/gripkit/features).", show_default=False)),
    ("json_output", bool, typer.Option(False, "--json", help="Print the final summary as one JSON object.")),
]


def _signature() -> tuple[inspect.Signature, dict[str, Any]]:
    parameters, annotations = [], {}
    for name, annotation, default in _FIXED:
        parameters.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default))
        annotations[name] = annotation
    for spec in settings.declared():  # None: not given (--config FILE, then the spec's default, fill it in)
        default = params.option(spec, given_default=None)
        parameters.append(inspect.Parameter(spec.name, inspect.Parameter.KEYWORD_ONLY, default=default))
        annotations[spec.name] = spec.kind | None
    return inspect.Signature(parameters), annotations


def train(**kwargs: Any) -> None:
    """Train the tactile encoder and the MPC (Sec. III-B of the paper) into a run folder."""
    fixed = {name: kwargs.pop(name) for name, _, _ in _FIXED}
    _train(**fixed, **kwargs)


train.__signature__, train.__annotations__ = _signature()  # type: ignore[attr-defined]
