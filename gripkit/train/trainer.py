"""The training run: data → samples → split → epochs (Adam, plateau schedule, paper loss) → checkpoints.

Everything random (split, batch order, initial weights, dropout) follows from the seed, and a resumed run
continues exactly where a stopped one would have gone: batch order is drawn from (seed, epoch) and the
torch RNG state is checkpointed.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..collect.labels import DEFAULT_MARGIN_COUNTS, TargetRule, TargetSettings
from ..control.encoder import Preprocessing
from ..errors import TrainingError, UsageError
from . import backbones, checkpoint
from .data import Source, open_sources
from .features import FeatureCache, default_cache_dir, file_digest
from .layer import MPCConstants, MPCLayer
from .metrics import baselines, report
from .model import HEAD_NORMS, Head, TactileModel, paper_loss
from .samples import SampleSet, build_samples
from .split import Split, split_by_trial

KINDS = ("two-agent", "single")
NORM_MEAN = (0.0,)
NORM_STD = (0.2,)
"""The paper's input normalisation after scaling to 0..1 (not ImageNet's statistics)."""
FEATURE_BATCH = 32
EVAL_BATCH = 512
PROBE_FRAMES = 4
"""Frames of the data kept to check the exported ONNX encoder against torch."""
FLUSH_FEATURES = 512
"""Features computed since the last shard that make a new one (an interrupted caching pass keeps them)."""


@dataclass(frozen=True)
class TrainConfig:
    """Every choice of a run, with the paper's values as defaults (Sec. III-B, Tables I–II)."""

    kind: str = "two-agent"
    backbone: str = "small"
    backbone_weights: str | None = None
    head_norm: str = "layer"
    image_px: int | None = None
    epochs: int = 200
    batch_size: int = 256
    lr: float = 1e-4
    weight_decay: float = 1e-4
    plateau_factor: float = 0.5
    plateau_patience: int = 10
    seed: int = 0
    val_fraction: float = 0.2
    val_material: str | None = None
    constants: MPCConstants = field(default_factory=MPCConstants)
    threads: int = 2
    target_rule: str = TargetRule.MARGIN.value
    target_margin_counts: float = DEFAULT_MARGIN_COUNTS

    @property
    def targets(self) -> TargetSettings:
        """The rule the targets are computed with (`gripkit.collect.labels`)."""
        return TargetSettings.parse(self.target_rule, self.target_margin_counts)

    @property
    def image_size(self) -> tuple[int, int]:
        px = self.image_px or backbones.DEFAULT_IMAGE_PX[self.backbone]
        return (px, px)

    def check(self) -> None:
        if self.kind not in KINDS:
            raise UsageError(f"--kind {self.kind!r} is not one of {', '.join(KINDS)}")
        backbones.spec(self.backbone)
        self.targets  # noqa: B018 - parses the rule and its margin, refusing bad ones
        if self.head_norm not in HEAD_NORMS:
            raise UsageError(f"--head-norm {self.head_norm!r} is not one of {', '.join(HEAD_NORMS)}")
        checks = {
            "--epochs": (self.epochs, 1, 100_000),
            "--batch-size": (self.batch_size, 2, 65_536),
            "--lr": (self.lr, 1e-12, 10.0),
            "--weight-decay": (self.weight_decay, 0.0, 10.0),
            "--plateau-factor": (self.plateau_factor, 1e-6, 0.999999),
            "--plateau-patience": (self.plateau_patience, 0, 100_000),
            "--seed": (self.seed, 0, 2**32 - 1),
            "--image-px": (self.image_size[0], 32, 1024),
            "--threads": (self.threads, 1, 256),
            "--horizon": (self.constants.horizon, 1, 100),
            "--embedding-size": (self.constants.embedding_size, 1, 128),
            "--dt": (self.constants.dt, 1e-4, 10.0),
        }
        for flag, (value, low, high) in checks.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and low <= value <= high):
                raise UsageError(f"{flag} must lie in {low:g}..{high:g}, got {value}")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["image_size"] = list(self.image_size)
        return out


@dataclass
class EpochRecord:
    epoch: int
    train_loss: float
    train_terminal_mae_mm: list[float]
    val_loss: float
    val_terminal_mae_mm: list[float]
    lr: float
    seconds: float

    def to_json(self) -> dict[str, Any]:
        return {"type": "epoch", **asdict(self)}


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
    probe_frames: list[np.ndarray]


Progress = Callable[[str, dict[str, Any]], None]
"""progress(event, fields): "prepare" (done, total), "batch" (epoch, batch, batches, loss), "epoch" (record)."""


def _quiet(event: str, fields: dict[str, Any]) -> None:  # noqa: ARG001
    return None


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
    """Train on the datasets at `paths`; checkpoints go to `checkpoints`, each epoch's record to `log`."""
    config.check()
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    sources, subs = open_sources(paths, config.targets)
    agents = sources[0].agents
    if config.kind == "two-agent" and agents != 2:
        raise UsageError(f"--kind two-agent needs two-agent data; {sources[0].path} has {agents} agent(s)")
    preprocessing = Preprocessing(config.image_size, NORM_MEAN, NORM_STD)
    spec = backbones.spec(config.backbone)
    backbone, features_fn, cache, backbone_file = _backbone(config, preprocessing, cache_dir)
    probe_frames = [image for pair in subs[0].load_images()[:PROBE_FRAMES] for image in pair]
    samples = build_samples(
        subs,
        preprocessing,
        features=features_fn,
        on_sub_trial=lambda done, total: progress("prepare", {"done": done, "total": total}),
    )
    if cache is not None:
        cache.flush()
    if config.kind == "single":
        samples = samples.per_agent()
    split = split_by_trial(
        samples, seed=config.seed, val_fraction=config.val_fraction, val_material=config.val_material
    )
    train_rows, val_rows = split.rows(samples)
    train_set, val_set = samples.take(train_rows), samples.take(val_rows)
    constants = MPCConstants(**{**asdict(config.constants), "agents": 1 if config.kind == "single" else 2})
    generator = torch.Generator().manual_seed(config.seed)
    head = Head(backbone.features, constants.embedding_size, config.head_norm)
    layer = MPCLayer(constants, generator=generator).double()
    model = TactileModel(head, layer, None if spec.frozen else backbone)
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.Adam(trainable, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimiser, mode="min", factor=config.plateau_factor, patience=config.plateau_patience
    )
    # The number of epochs is not part of a run's identity: --resume with more epochs extends a run.
    identity = {k: v for k, v in config.to_json().items() if k != "epochs"}
    fingerprint = {"config": json.loads(json.dumps(identity)), "data_hash": samples.data_hash,
                   "split": split.to_json()}
    history: list[EpochRecord] = []
    start_epoch = 1
    if resume:
        state = checkpoint.load_latest(checkpoints, fingerprint)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["torch_rng"])
        history = [EpochRecord(**record) for record in state["history"]]
        start_epoch = int(state["epoch"]) + 1
    batcher = _Batcher(train_set, preprocessing, spec.frozen)
    val_batcher = _Batcher(val_set, preprocessing, spec.frozen)
    for epoch in range(start_epoch, config.epochs + 1):
        started = time.perf_counter()
        order = np.random.default_rng([config.seed, epoch]).permutation(len(train_set))
        train_loss, train_mae = _train_epoch(model, optimiser, batcher, order, config, epoch, checkpoints, progress)
        val_loss, terminal = evaluate(model, val_batcher, len(val_set))
        mae = np.mean(np.abs(terminal - val_set.target_mm), axis=0).tolist()
        scheduler.step(val_loss)
        record = EpochRecord(
            epoch=epoch,
            train_loss=train_loss,
            train_terminal_mae_mm=train_mae,
            val_loss=val_loss,
            val_terminal_mae_mm=[float(x) for x in mae],
            lr=float(optimiser.param_groups[0]["lr"]),
            seconds=time.perf_counter() - started,
        )
        history.append(record)
        checkpoint.save(
            checkpoints,
            epoch,
            {
                "epoch": epoch,
                "fingerprint": fingerprint,
                "model": model.state_dict(),
                "optimiser": optimiser.state_dict(),
                "scheduler": scheduler.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "history": [asdict(h) for h in history],
            },
        )
        log(record.to_json())
        progress("epoch", {"record": record, "epochs": config.epochs})
    _, terminal = evaluate(model, val_batcher, len(val_set))
    metrics = report(val_set, terminal, baselines(train_set, val_set))
    return TrainedRun(
        config=config,
        model=model,
        backbone=backbone,
        preprocessing=preprocessing,
        sources=sources,
        split=split,
        train=train_set,
        val=val_set,
        history=history,
        metrics=metrics,
        backbone_file=backbone_file,
        probe_frames=probe_frames,
    )


def _backbone(
    config: TrainConfig, preprocessing: Preprocessing, cache_dir: Path | None
) -> tuple[torch.nn.Module, Callable | None, FeatureCache | None, str | None]:
    """The backbone; for a frozen one also its cached feature function, the cache and its weights file."""
    spec = backbones.spec(config.backbone)
    if not spec.frozen:
        if config.backbone_weights is not None:
            raise UsageError(f"--backbone-weights is for the frozen ResNets; {config.backbone!r} trains from scratch")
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
        },
    )
    return backbone, _frozen_features(backbone, preprocessing, cache), cache, str(weights_path)


def _train_epoch(
    model: TactileModel,
    optimiser: torch.optim.Optimizer,
    batcher: _Batcher,
    order: np.ndarray,
    config: TrainConfig,
    epoch: int,
    checkpoints: Path,
    progress: Progress,
) -> tuple[float, list[float]]:
    """One pass over the training rows in `order`: the mean loss and each agent's terminal MAE (mm, in train
    mode, as the batches went). A non-finite loss stops the run."""
    model.train()
    batches = _batches(order, config.batch_size)
    total, error = 0.0, 0.0
    for number, rows in enumerate(batches, start=1):
        inputs, p, v, target = batcher.get(rows)
        openings = model(inputs, p, v)
        loss = paper_loss(openings, target)
        if not torch.isfinite(loss):
            raise TrainingError(
                f"training diverged at epoch {epoch}, batch {number}: the loss is {loss.item()} "
                f"(try a smaller --lr than {config.lr:g}); the last checkpoint is kept in {checkpoints}"
            )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        value = loss.item()
        total += value * len(rows)
        error = error + (openings[..., -1].detach() - target).abs().sum(dim=0).numpy()
        progress("batch", {"epoch": epoch, "batch": number, "batches": len(batches), "loss": value})
    rows_seen = max(1, len(order))
    return total / rows_seen, [float(e) / rows_seen for e in np.atleast_1d(error)]


def _batches(order: np.ndarray, size: int) -> list[np.ndarray]:
    """Batches of `order`; a last batch of one row joins the previous one (batch norm needs two)."""
    batches = [order[i : i + size] for i in range(0, len(order), size)]
    if len(batches) > 1 and len(batches[-1]) < 2:
        batches[-2] = np.concatenate([batches[-2], batches.pop()])
    return batches


class _Batcher:
    """Rows of a sample set as tensors: frames normalised by the runtime's preprocessing, or cached features."""

    def __init__(self, samples: SampleSet, preprocessing: Preprocessing, features: bool) -> None:
        self.samples = samples
        self.preprocessing = preprocessing
        self.features = features

    def get(self, rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        s = self.samples
        if self.features:
            inputs = torch.from_numpy(np.ascontiguousarray(s.inputs[rows], dtype=np.float32))
        else:
            frames = s.inputs[rows]
            batch, agents = frames.shape[:2]
            flat = self.preprocessing.normalise(frames.reshape(batch * agents, *frames.shape[2:]))
            inputs = torch.from_numpy(flat).reshape(batch, agents, *flat.shape[1:])
        return (
            inputs,
            torch.from_numpy(s.opening_mm[rows]).double(),
            torch.from_numpy(s.velocity_mm_s[rows]).double(),
            torch.from_numpy(s.target_mm[rows]).double(),
        )


def evaluate(model: TactileModel, batcher: _Batcher, rows: int) -> tuple[float, np.ndarray]:
    """Mean paper loss over `rows` and the terminal predictions (rows, agents), in eval mode."""
    model.eval()
    total, terminal = 0.0, []
    with torch.no_grad():
        for start in range(0, rows, EVAL_BATCH):
            index = np.arange(start, min(rows, start + EVAL_BATCH))
            inputs, p, v, target = batcher.get(index)
            openings = model(inputs, p, v)
            total += float(paper_loss(openings, target)) * len(index)
            terminal.append(openings[..., -1].numpy())
    return total / max(1, rows), np.concatenate(terminal)


def _frozen_features(
    backbone: torch.nn.Module, preprocessing: Preprocessing, cache: FeatureCache
) -> Callable[[list[np.ndarray], list[bytes]], np.ndarray]:
    """Features of resized frames: from the cache where known, else the frozen backbone (then cached)."""

    def compute(resized: list[np.ndarray], keys: list[bytes]) -> np.ndarray:
        out: list[np.ndarray | None] = [cache.get(k) for k in keys]
        missing = [i for i, f in enumerate(out) if f is None]
        for start in range(0, len(missing), FEATURE_BATCH):
            chunk = missing[start : start + FEATURE_BATCH]
            batch = torch.from_numpy(preprocessing.normalise([resized[i] for i in chunk]))
            with torch.no_grad():
                values = backbone(batch).numpy()
            for i, value in zip(chunk, values, strict=True):
                cache.put(keys[i], value)
                out[i] = value
        if cache.pending >= FLUSH_FEATURES:
            cache.flush()
        return np.stack(out)  # type: ignore[arg-type]

    return compute
