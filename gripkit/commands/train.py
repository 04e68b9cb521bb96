"""`gripkit train`: learn the encoder and the MPC from datasets and write the weights bundle (needs torch)."""

from __future__ import annotations

import importlib.util
import json
import logging
from pathlib import Path
from typing import Any

import typer

from ..console import live_display, stderr_console

INSTALL_HINT = "pip install 'gripkit[train]'"


def register(app: typer.Typer) -> None:
    """Add `train` to the root app."""
    app.command("train")(train)


def train(
    data: list[Path] = typer.Argument(..., help="Dataset folders or .h5 packs (recorded on one rig)."),
    out: Path = typer.Option(..., "--out", "-o", help="Weights bundle to write (.npz)."),
    kind: str = typer.Option("two-agent", "--kind", help="two-agent (the paper's) or single (LeTac-MPC)."),
    backbone: str = typer.Option("small", "--backbone", help="small (trained end to end), resnet18, resnet152."),
    backbone_weights: Path | None = typer.Option(
        None, "--backbone-weights", help="ImageNet weights of a ResNet (torchvision's .pth); else torch's cache."
    ),
    head_norm: str = typer.Option(
        "layer", "--head-norm", help="Head normalisation: layer, batch (the authors' code) or none."
    ),
    image_px: int | None = typer.Option(None, "--image-px", help="Network input side (default 112 small, 224 ResNet)."),
    epochs: int = typer.Option(200, "--epochs", help="Epochs (the paper: 200)."),
    batch_size: int = typer.Option(256, "--batch-size", help="Samples per batch."),
    lr: float = typer.Option(1e-4, "--lr", help="Adam learning rate."),
    weight_decay: float = typer.Option(1e-4, "--weight-decay", help="Adam weight decay."),
    plateau_factor: float = typer.Option(0.5, "--plateau-factor", help="LR factor when validation stalls."),
    plateau_patience: int = typer.Option(10, "--plateau-patience", help="Epochs without progress before that."),
    seed: int = typer.Option(0, "--seed", help="Fixes the split, the initial weights and the batch order."),
    val_fraction: float = typer.Option(0.2, "--val-fraction", help="Share of trials (not frames) that validate."),
    val_material: str | None = typer.Option(None, "--val-material", help="Hold this whole material out instead."),
    horizon: int = typer.Option(15, "--horizon", help="MPC horizon N (the paper: 15)."),
    embedding_size: int = typer.Option(20, "--embedding-size", help="Embedding size M (the paper: 20)."),
    dt: float = typer.Option(0.1, "--dt", help="MPC period in s: the control rate it will run at (paper: 10 Hz)."),
    threads: int = typer.Option(2, "--threads", help="CPU threads for torch."),
    target_rule: str = typer.Option(
        "margin", "--target-rule",
        help="margin: every frame's target is the slippage opening less --target-margin-counts gripper counts "
        "(inside the holding region); paper: the slippage opening itself, as the paper labels.",
    ),
    target_margin_counts: float = typer.Option(
        2.0, "--target-margin-counts", help="The margin of the margin rule, in gripper position counts (0-10).",
    ),
    cache: Path | None = typer.Option(None, "--cache", help="Feature cache of frozen backbones (~/.cache/gripkit)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the last checkpoint of this run."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing bundle, log and checkpoints."),
    json_output: bool = typer.Option(False, "--json", help="Print the final summary as one JSON object."),
) -> None:
    """Train the tactile encoder and the MPC (Sec. III-B of the paper) and export the weights bundle."""
    from ..errors import Interrupted, UsageError

    try:  # gripkit.train is the one package that imports torch
        from ..train import checkpoint
        from ..train.export import export
        from ..train.layer import MPCConstants
        from ..train.trainer import TrainConfig
        from ..train.trainer import train as run_training
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] != "torch":
            raise
        raise UsageError(f"gripkit train needs the training extra (torch): {INSTALL_HINT}") from None
    from ..interrupts import stop_signals_as_interrupt
    from ..train.metrics import summary_lines

    config = TrainConfig(
        kind=kind, backbone=backbone, backbone_weights=None if backbone_weights is None else str(backbone_weights),
        head_norm=head_norm, image_px=image_px, epochs=epochs, batch_size=batch_size, lr=lr, weight_decay=weight_decay,
        plateau_factor=plateau_factor, plateau_patience=plateau_patience, seed=seed, val_fraction=val_fraction,
        val_material=val_material, threads=threads, target_rule=target_rule,
        target_margin_counts=target_margin_counts,
        constants=MPCConstants(horizon=horizon, embedding_size=embedding_size, dt=dt),
    )
    config.check()
    paths = _Outputs(out)
    paths.claim(resume=resume, force=force)
    display = _Display(enabled=live_display(json_output))
    with stop_signals_as_interrupt(), paths.open_log(resume) as log, display:
        try:
            run = run_training(
                data, config, checkpoints=paths.checkpoints, log=log, resume=resume, cache_dir=cache,
                progress=display.update,
            )
        except KeyboardInterrupt:
            kept = checkpoint.saved_epochs(paths.checkpoints)
            where = (
                f"epoch {kept[-1]}'s checkpoint in {paths.checkpoints} is kept: continue with --resume"
                if kept else "no epoch had finished"
            )
            raise Interrupted(f"training stopped by the user; no bundle written; {where}") from None
        written, difference = export(run, out)
        plot = _plot(run, paths.plot)
        log({"type": "result", "weights": str(written), "validation": run.metrics})
    summary = {
        "weights": str(written), "kind": config.kind, "backbone": config.backbone, "epochs": len(run.history),
        "samples": {"train": len(run.train), "validation": len(run.val)}, "split": run.split.rule,
        "validation": run.metrics, "log": str(paths.log), "plot": None if plot is None else str(plot),
        "checkpoints": str(paths.checkpoints), "onnx_max_difference": difference,
    }
    if json_output:
        typer.echo(json.dumps(summary, allow_nan=False))
        return
    for line in summary_lines(run.metrics):
        typer.echo(line)
    typer.echo(f"wrote {config.kind} weights to {written} (log {paths.log}, checkpoints {paths.checkpoints})")


class _Outputs:
    """The files a run writes beside the bundle; none is overwritten unless --force (or --resume for the log)."""

    def __init__(self, out: Path) -> None:
        from ..train.checkpoint import checkpoint_dir

        self.out = out
        self.log = out.with_name(out.stem + ".train.jsonl")
        self.plot = out.with_name(out.stem + ".loss.png")
        self.checkpoints = checkpoint_dir(out)

    def claim(self, *, resume: bool, force: bool) -> None:
        from ..errors import UsageError
        from ..train.checkpoint import saved_epochs

        if self.out.suffix != ".npz":
            raise UsageError(f"--out {self.out}: a weights bundle is a .npz file")
        if not self.out.parent.is_dir():
            raise UsageError(f"--out {self.out}: folder {self.out.parent} does not exist")
        if self.out.is_dir():
            raise UsageError(f"--out {self.out} is a folder")
        if resume and force:
            raise UsageError("--resume continues a run and --force starts one over: give one of them")
        # --resume continues (or extends) the run whose outputs these are: it may replace its own bundle and plot.
        existing = [] if resume else [p for p in (self.out, self.plot, self.log) if p.exists()]
        if not resume and saved_epochs(self.checkpoints):
            existing.append(self.checkpoints)
        if existing and not force:
            raise UsageError(
                f"{existing[0]} already exists (pass --force to start over, or --resume to continue that run)"
            )
        if force:
            for epoch_file in self.checkpoints.glob("epoch_*.pt") if self.checkpoints.is_dir() else []:
                epoch_file.unlink()
            self.log.unlink(missing_ok=True)

    def open_log(self, resume: bool) -> _Log:
        return _Log(self.log, append=resume)


class _Log:
    """JSON lines, one per epoch, flushed as written; the file is made by the first record (a run that fails
    before its first epoch leaves none behind)."""

    def __init__(self, path: Path, *, append: bool) -> None:
        self.path = path
        self.append = append
        self._handle = None

    def __enter__(self) -> _Log:
        return self

    def __call__(self, record: dict[str, Any]) -> None:
        from ..errors import DataError

        try:
            if self._handle is None:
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
        logging.getLogger("gripkit.train").warning(f"no loss plot written (matplotlib is missing: {INSTALL_HINT})")
        return None
    from ..train.plot import plot_history

    return plot_history(run.history, path, title=f"gripkit train: {run.config.kind}, {run.config.backbone}")


class _Display:
    """Epoch, batch, losses and ETA on stderr while it is a terminal (rich); nothing otherwise."""

    def __init__(self, *, enabled: bool) -> None:
        self.enabled = enabled
        self._progress = None
        self._tasks: dict[str, Any] = {}

    def __enter__(self) -> _Display:
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(
                TextColumn("{task.description:<10}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"), console=stderr_console(), transient=True,
            )
            self._progress.start()
        return self

    def _task(self, name: str, total: int) -> Any:
        if name not in self._tasks:
            self._tasks[name] = self._progress.add_task(name, total=total, info="")
        return self._tasks[name]

    def update(self, event: str, fields: dict[str, Any]) -> None:
        if self._progress is None:
            return
        if event == "prepare":
            self._progress.update(self._task("loading", fields["total"]), completed=fields["done"])
        elif event == "batch":
            task = self._task("batch", fields["batches"])
            self._progress.update(task, total=fields["batches"], completed=fields["batch"],
                                  info=f"loss {fields['loss']:.4g}")
        elif event == "epoch":
            record = fields["record"]
            mae = " / ".join(f"{x:.3f}" for x in record.val_terminal_mae_mm)
            self._progress.update(
                self._task("epochs", fields["epochs"]), completed=record.epoch,
                info=f"train {record.train_loss:.4g}  val {record.val_loss:.4g}  terminal MAE {mae} mm",
            )

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
