"""The training run: data → samples → split → epochs (Adam, plateau schedule, paper loss, early stopping on
validation) → checkpoints.

Everything random (split, batch order, initial weights, dropout, fed velocities, augmentation) follows from
the seed, and a resumed run continues exactly where a stopped one would have gone: batch order and the
learning options' draws come from (seed, epoch), dropout's generator state is checkpointed. Dropout and the
draws are made on the CPU, so a CUDA run follows the same path as a CPU run of the same seed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder import Preprocessing
from gripkit.dataset.split import Split, split_by_trial
from gripkit.errors import TrainingError, UsageError
from gripkit.train import backbones, checkpoint
from gripkit.train.batches import Batcher, Draws, batches
from gripkit.train.data import Source, open_sources
from gripkit.train.device import describe_device, deterministic, resolve_device
from gripkit.train.features import FeatureCache, default_cache_dir, file_digest
from gripkit.train.layer import MPCConstants, MPCLayer
from gripkit.train.metrics import baselines, report
from gripkit.train.model import Head, TactileModel, paper_loss
from gripkit.train.samples import SampleSet, build_samples
from gripkit.train.settings import Augment, TrainConfig

NORM_MEAN = (0.0,)
NORM_STD = (0.2,)
"""The paper's input normalisation after scaling to 0..1 (not ImageNet's statistics)."""
FEATURE_BATCH = 32
EVAL_BATCH = 512
PROBE_FRAMES = 4
"""Frames of the data kept to check the exported ONNX encoder against torch."""
FLUSH_FEATURES = 512
"""Features computed since the last shard that make a new one (an interrupted caching pass keeps them)."""
IMPROVEMENT_MM = 1e-4
"""A validation error at least this much below the best so far is an improvement (early stopping)."""


@dataclass
class EpochRecord:
    epoch: int
    train_loss: float
    train_terminal_mae_mm: list[float]
    val_loss: float
    val_terminal_mae_mm: list[float]
    lr: float
    seconds: float
    val_error_mm: float = float("nan")
    """The mean of the agents' validation terminal MAE: what early stopping and the progress lines follow."""
    best: bool = False
    """The best validation error so far."""

    def to_json(self) -> dict[str, Any]:
        return {"type": "epoch", **asdict(self)}


@dataclass
class Probe:
    """Real frames of the data (and their references) the exported ONNX encoder is checked on."""

    frames: list[np.ndarray]
    references: list[np.ndarray] | None


@dataclass
class TrainedRun:
    """What `export` needs: the model, its preprocessing, the data it saw and how it did."""

    config: TrainConfig
    model: TactileModel
    backbone: torch.nn.Module
    preprocessing: Preprocessing
    sources: list[Source]
    split: Split
    train: SampleSet
    val: SampleSet
    history: list[EpochRecord]
    metrics: dict[str, Any]
    backbone_file: str | None
    probe: Probe
    device: dict[str, str] = field(default_factory=dict)
    exported_epoch: int = 0
    stopped_early: bool = False


Progress = Callable[[str, dict[str, Any]], None]
"""progress(event, fields): "prepare" (done, total), "batch" (epoch, batch, batches, loss), "epoch" (record,
epochs, elapsed_s)."""


def _quiet(event: str, fields: dict[str, Any]) -> None:
    return None


@dataclass
class _Best:
    """Early stopping's memory: the best validation error, its epoch and parameters, epochs since."""

    error_mm: float = float("inf")
    epoch: int = 0
    since: int = 0
    state: dict[str, torch.Tensor] | None = None

    def update(self, epoch: int, error_mm: float, model: TactileModel) -> bool:
        if error_mm < self.error_mm - IMPROVEMENT_MM:
            self.error_mm, self.epoch, self.since = error_mm, epoch, 0
            self.state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
            return True
        self.since += 1
        return False

    def to_json(self) -> dict[str, Any]:
        return {"error_mm": self.error_mm, "epoch": self.epoch, "since": self.since, "state": self.state}


def train(
    paths: Sequence[Path],
    config: TrainConfig,
    *,
    checkpoints: Path,
    log: Callable[[dict[str, Any]], None],
    resume: bool = False,
    cache_dir: Path | None = None,
    progress: Progress = _quiet,
) -> TrainedRun:
    """Train on the datasets at `paths`; the checkpoint goes to `checkpoints`, each epoch's record to `log`."""
    config.check()
    device = resolve_device(config.device)
    deterministic(device)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    sources, subs = open_sources(paths, config.targets)
    agents = sources[0].agents
    if config.kind == ControllerKind.TWO_AGENT and agents != 2:
        raise UsageError(f"the controller kind two-agent needs two-agent data; {sources[0].path} has {agents} agent(s)",
                         settings=("the controller kind",))
    preprocessing = Preprocessing(config.image_size, NORM_MEAN, NORM_STD, config.encoder_input)
    spec = backbones.spec(config.backbone)
    if config.augmentation is not Augment.NONE and spec.frozen:
        raise UsageError(f"augmentation is for backbones trained end to end; {config.backbone}'s features are cached",
                         settings=("augmentation",))
    backbone, features_fn, cache, backbone_file = _backbone(config, preprocessing, cache_dir, device)
    samples = build_samples(
        subs,
        preprocessing,
        features=features_fn,
        on_sub_trial=lambda done, total: progress("prepare", {"done": done, "total": total}),
    )
    probe = _probe(subs[0], preprocessing)
    if cache is not None:
        cache.flush()
    if config.kind == ControllerKind.SINGLE:
        samples = samples.per_agent()
    split = split_by_trial(
        dict(zip(samples.trial_key.tolist(), samples.material.tolist(), strict=True)),
        seed=config.seed, val_fraction=config.val_fraction, val_material=config.val_material,
    )
    train_rows, val_rows = split.rows(samples.trial_key)
    train_set, val_set = samples.take(train_rows), samples.take(val_rows)
    constants = MPCConstants(
        agents=1 if config.kind == ControllerKind.SINGLE else 2, embedding_size=config.embedding_size,
        horizon=config.horizon, dt=config.dt,
    )
    generator = torch.Generator().manual_seed(config.seed)
    head = Head(backbone.features, constants.embedding_size, config.head_norm, seed=config.seed)
    layer = MPCLayer(constants, generator=generator).double()
    model = TactileModel(head, layer, None if spec.frozen else backbone).to(device)
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.Adam(trainable, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimiser, mode="min", factor=config.plateau_factor, patience=config.plateau_patience
    )
    fingerprint = {"config": json.loads(json.dumps(config.identity())), "data_hash": samples.data_hash,
                   "split": split.to_json()}
    history: list[EpochRecord] = []
    best = _Best()
    start_epoch = 1
    if resume:
        state = checkpoint.load_latest(checkpoints, fingerprint)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        scheduler.load_state_dict(state["scheduler"])
        head.dropout.generator.set_state(state["dropout_rng"])
        history = [EpochRecord(**record) for record in state["history"]]
        best = _Best(**state["best"])
        start_epoch = int(state["epoch"]) + 1
    batcher = Batcher(train_set, preprocessing, frozen=spec.frozen, device=device, velocity=config.velocity,
                      augment=config.augmentation)
    val_batcher = Batcher(val_set, preprocessing, frozen=spec.frozen, device=device)
    started = time.perf_counter() - sum(r.seconds for r in history)
    stopped_early = _stopping(config, best)
    for epoch in range(start_epoch, config.epochs + 1):
        if stopped_early:
            break
        epoch_start = time.perf_counter()
        order = np.random.default_rng([config.seed, epoch]).permutation(len(train_set))
        train_loss, train_mae = _train_epoch(model, optimiser, batcher, order, config, epoch, progress)
        val_loss, terminal = evaluate(model, val_batcher, len(val_set))
        if not np.isfinite(val_loss):
            raise TrainingError(f"training diverged at epoch {epoch}: the validation loss is {val_loss} "
                                f"(try a smaller learning rate than {config.lr:g})", settings=("learning rate",))
        mae = [float(x) for x in np.mean(np.abs(terminal - val_set.target_mm), axis=0)]
        scheduler.step(val_loss)
        improved = best.update(epoch, float(np.mean(mae)), model)
        record = EpochRecord(
            epoch=epoch, train_loss=train_loss, train_terminal_mae_mm=train_mae, val_loss=val_loss,
            val_terminal_mae_mm=mae, lr=float(optimiser.param_groups[0]["lr"]),
            seconds=time.perf_counter() - epoch_start, val_error_mm=float(np.mean(mae)), best=improved,
        )
        history.append(record)
        stopped_early = _stopping(config, best)
        checkpoint.save(checkpoints, epoch, {
            "epoch": epoch, "fingerprint": fingerprint, "model": model.state_dict(),
            "optimiser": optimiser.state_dict(), "scheduler": scheduler.state_dict(),
            "dropout_rng": head.dropout.generator.get_state(), "history": [asdict(h) for h in history],
            "best": best.to_json(),
        })
        log(record.to_json())
        progress("epoch", {"record": record, "epochs": config.epochs, "elapsed_s": time.perf_counter() - started,
                           "best_epoch": best.epoch, "best_error_mm": best.error_mm})
    exported = history[-1].epoch if history else 0
    if config.early_stop and best.state is not None:
        model.load_state_dict(best.state)
        exported = best.epoch
    _, terminal = evaluate(model, val_batcher, len(val_set))
    metrics = report(val_set, terminal, baselines(train_set, val_set))
    return TrainedRun(
        config=config, model=model.cpu(), backbone=backbone.cpu(), preprocessing=preprocessing, sources=sources,
        split=split, train=train_set, val=val_set, history=history, metrics=metrics, backbone_file=backbone_file,
        probe=probe, device=describe_device(device), exported_epoch=exported, stopped_early=stopped_early,
    )


def _stopping(config: TrainConfig, best: _Best) -> bool:
    return bool(config.early_stop) and best.epoch > 0 and best.since >= config.early_stop


def _probe(sub: Any, preprocessing: Preprocessing) -> Probe:
    frames = [image for pair in sub.load_images()[:PROBE_FRAMES] for image in pair]
    if not preprocessing.needs_references:
        return Probe(frames, None)
    references = list(sub.load_references())
    return Probe(frames, [references[i % len(references)] for i in range(len(frames))])


def _backbone(
    config: TrainConfig, preprocessing: Preprocessing, cache_dir: Path | None, device: torch.device
) -> tuple[torch.nn.Module, Callable | None, FeatureCache | None, str | None]:
    """The backbone; for a frozen one also its cached feature function, the cache and its weights file."""
    spec = backbones.spec(config.backbone)
    if not spec.frozen:
        if config.backbone_weights is not None:
            raise UsageError(f"backbone weights are for the frozen ResNets; {config.backbone!r} trains from scratch",
                             settings=("backbone weights",))
        return spec.build(), None, None, None
    given = None if config.backbone_weights is None else Path(config.backbone_weights)
    weights_path = backbones.find_checkpoint(config.backbone, given)
    backbone = backbones.load_frozen(config.backbone, weights_path)
    cache = FeatureCache(
        cache_dir or default_cache_dir(),
        {
            "backbone": config.backbone,
            "weights_sha256": file_digest(weights_path),
            "preprocessing": [list(preprocessing.image_size), list(NORM_MEAN), list(NORM_STD)],
            **({"input": preprocessing.input.value} if preprocessing.needs_references else {}),
        },
    )
    return backbone, _frozen_features(backbone, preprocessing, cache, device), cache, str(weights_path)


def _train_epoch(
    model: TactileModel,
    optimiser: torch.optim.Optimizer,
    batcher: Batcher,
    order: np.ndarray,
    config: TrainConfig,
    epoch: int,
    progress: Progress,
) -> tuple[float, list[float]]:
    """One pass over the training rows in `order`: the mean loss and each agent's terminal MAE (mm, in train
    mode, as the batches went). A non-finite loss stops the run."""
    model.train()
    draws = Draws.of(config.seed, epoch)
    rows_of = batches(order, config.batch_size)
    total, error = 0.0, None
    for number, rows in enumerate(rows_of, start=1):
        inputs, p, v, target = batcher.get(rows, draws)
        openings = model(inputs, p, v)
        loss = paper_loss(openings, target)
        if not torch.isfinite(loss):
            raise TrainingError(
                f"training diverged at epoch {epoch}, batch {number}: the loss is {loss.item()} "
                f"(try a smaller learning rate than {config.lr:g})", settings=("learning rate",)
            )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        value = loss.item()
        total += value * len(rows)
        batch_error = (openings[..., -1].detach() - target).abs().sum(dim=0)
        error = batch_error if error is None else error + batch_error
        progress("batch", {"epoch": epoch, "batch": number, "batches": len(rows_of), "loss": value})
    rows_seen = max(1, len(order))
    errors = np.atleast_1d(error.cpu().numpy()) if error is not None else np.zeros(1)
    return total / rows_seen, [float(e) / rows_seen for e in errors]


def evaluate(model: TactileModel, batcher: Batcher, rows: int) -> tuple[float, np.ndarray]:
    """Mean paper loss over `rows` and the terminal predictions (rows, agents), in eval mode."""
    model.eval()
    total, terminal = 0.0, []
    with torch.no_grad():
        for start in range(0, rows, EVAL_BATCH):
            index = np.arange(start, min(rows, start + EVAL_BATCH))
            inputs, p, v, target = batcher.get(index)
            openings = model(inputs, p, v)
            total += float(paper_loss(openings, target)) * len(index)
            terminal.append(openings[..., -1].cpu().numpy())
    return total / max(1, rows), np.concatenate(terminal) if terminal else np.zeros((0, 1))


def _frozen_features(
    backbone: torch.nn.Module, preprocessing: Preprocessing, cache: FeatureCache, device: torch.device
) -> Callable[[list[np.ndarray], list[bytes], np.ndarray | None], np.ndarray]:
    """Features of resized frames: from the cache where known, else the frozen backbone on `device` (then
    cached)."""
    backbone.to(device)

    def compute(resized: list[np.ndarray], keys: list[bytes], offsets: np.ndarray | None) -> np.ndarray:
        out: list[np.ndarray | None] = [cache.get(k) for k in keys]
        missing = [i for i, f in enumerate(out) if f is None]
        for start in range(0, len(missing), FEATURE_BATCH):
            chunk = missing[start : start + FEATURE_BATCH]
            own = None if offsets is None else offsets[chunk]
            batch = torch.from_numpy(preprocessing.normalise([resized[i] for i in chunk], None, own)).to(device)
            with torch.no_grad():
                values = backbone(batch).cpu().numpy()
            for i, value in zip(chunk, values, strict=True):
                cache.put(keys[i], value)
                out[i] = value
        if cache.pending >= FLUSH_FEATURES:
            cache.flush()
        return np.stack(out)  # type: ignore[arg-type]

    return compute
