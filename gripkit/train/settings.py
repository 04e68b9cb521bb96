"""The settings of a training run, each declared once: its name, type, default, range or choices and help.

`TrainConfig` is the declaration; `gripkit train`'s options are built from its fields (`commands/train.py`),
a run's `config.toml` is written and read back against it (`config_file.py`), and `TrainConfig.check` holds
every value, wherever it came from, to its range. Stdlib only: `gripkit --help` builds the options without
torch or numpy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import StrEnum
from typing import Any

from gripkit.control.defaults import LEARNED
from gripkit.control.encoder_input import EncoderInput
from gripkit.control.paper import PAPER_CONSTANTS
from gripkit.dataset.target_rule import DEFAULT_MARGIN_COUNTS, MAX_MARGIN_COUNTS, TargetRule
from gripkit.params import Param, check_group, param, spec_of, specs
from gripkit.params import flag as flag

KINDS = tuple(kind.value for kind in LEARNED)
"""The learned controllers a run trains (`gripkit.control.defaults.LEARNED`)."""
BACKBONES = ("small", "resnet18", "resnet152")
DEFAULT_IMAGE_PX = {"small": 112, "resnet18": 224, "resnet152": 224}
"""The paper feeds 224×224 to its ResNet; the compact CNN defaults to less, what a CPU trains in reasonable time."""
HEAD_NORMS = ("layer", "batch", "none")
DEVICES = ("auto", "cpu", "cuda")


class FedVelocity(StrEnum):
    """The velocity fed to the MPC layer in training (validation always feeds the measured one)."""

    MEASURED = "measured"
    """The command velocity of the recording (`gripkit.control.feedback`), what the closed loop feeds."""
    RANDOM = "random"
    """Drawn U(−RANDOM_VELOCITY_MM_S, +RANDOM_VELOCITY_MM_S) per sample and agent, as LeTac-MPC trains."""


class Augment(StrEnum):
    """Image augmentation of the training batches (backbones trained end to end only)."""

    NONE = "none"
    PHOTOMETRIC = "photometric"
    """Per-sample channel gains and sensor noise: what differs between sessions and sensors."""
    ALL = "all"
    """Those and shifts of a pixel or two. On real GelSight frames this erased what the model learns (the
    markers' positions carry the contact): docs/training.md."""


RANDOM_VELOCITY_MM_S = 1.0
"""LeTac-MPC's training draws the fed velocity uniformly in ±1 mm/s."""


def setting(default: Any, help: str, *, identity: bool = True, **rule: Any) -> Any:  # noqa: A002
    """A `TrainConfig` field: its spec (`gripkit.params`), and whether it is part of what a run is (`--resume`
    refuses a change of an identity setting; epochs, early stopping, device and threads may change)."""
    return param(default, help, meta={"identity": identity}, **rule)


@dataclass(frozen=True)
class TrainConfig:
    """Every choice of a run. Defaults: the paper's where it states one (Sec. III-B, Tables I–II), else what
    generalised best on real frames split by trial (docs/training.md)."""

    kind: str = setting("two-agent", "two-agent (the paper's) or single (LeTac-MPC).", choices=KINDS)
    backbone: str = setting("small", "small (trained end to end), resnet18 or resnet152 (frozen, ImageNet).",
                            choices=BACKBONES)
    backbone_weights: str | None = setting(
        None, "A frozen ResNet's ImageNet weights: torchvision's .pth file (default: looked up in torch's cache, "
        "TORCH_HOME/hub/checkpoints; never downloaded).", optional=True)
    head_norm: str = setting("layer", "Head normalisation: layer, batch (the authors' code) or none.",
                             choices=HEAD_NORMS)
    image_px: int | None = setting(
        None, f"Network input side in px (default {DEFAULT_IMAGE_PX['small']} small, 224 ResNet).",
        low=32, high=1024, optional=True, unit="px")
    input: str = setting(
        EncoderInput.DIFFERENCE.value, "Encoder input: difference (the frame minus the sensor's no-contact "
        "reference: it holds unseen objects, docs/training.md), or frame (the paper's).",
        choices=tuple(e.value for e in EncoderInput))
    fed_velocity: str = setting(
        FedVelocity.MEASURED.value, f"Velocity fed in training: measured, or random (U(±{RANDOM_VELOCITY_MM_S:g}) "
        "mm/s, LeTac-MPC's).", choices=tuple(e.value for e in FedVelocity))
    augment: str = setting(
        Augment.NONE.value, "Augment training images (end-to-end backbones): none, photometric (per-sample gains "
        "and noise) or all (and shifts of a pixel or two).", choices=tuple(e.value for e in Augment))
    epochs: int = setting(200, "Most epochs (the paper: 200).", low=1, high=100_000, identity=False)
    early_stop: int = setting(
        40, "Stop after this many epochs without a better validation error and keep the best epoch (0: run "
        "every epoch, keep the last).", low=0, high=100_000, identity=False, unit="epochs")
    batch_size: int = setting(256, "Samples per batch.", low=2, high=65_536)
    lr: float = setting(1e-3, "Adam learning rate (the paper: 1e-4).", low=1e-12, high=10.0)
    weight_decay: float = setting(1e-4, "Adam weight decay.", low=0.0, high=10.0)
    plateau_factor: float = setting(0.5, "Learning-rate factor when validation stalls.", low=1e-6, high=0.999999)
    plateau_patience: int = setting(10, "Epochs without progress before that.", low=0, high=100_000,
                                    unit="epochs")
    seed: int = setting(0, "Fixes the split, the initial weights, the batch order, dropout and augmentation.",
                        low=0, high=2**32 - 1)
    val_fraction: float = setting(
        0.2, "Share of each material's trials (not frames) that validate (at least one where there are two).",
        low=0.01, high=0.99)
    val_material: str | None = setting(None, "Hold this whole material out instead.", optional=True)
    horizon: int = setting(int(PAPER_CONSTANTS["N"]), "MPC horizon N (the paper: 15).", low=1, high=100,
                          )
    embedding_size: int = setting(int(PAPER_CONSTANTS["M"]), "Embedding size M (the paper: 20).", low=1, high=128,
                                 )
    dt: float = setting(float(PAPER_CONSTANTS["dt"]), "MPC period: the control rate it will run at (paper: 10 Hz).",
                        low=1e-4, high=10.0, unit="s")
    target_rule: str = setting(
        TargetRule.MARGIN.value, "margin: every frame's target is the slippage opening less the target margin in "
        "gripper counts (inside the holding region); paper: the slippage opening itself, as the paper labels.",
        choices=tuple(r.value for r in TargetRule))
    target_margin_counts: float = setting(
        DEFAULT_MARGIN_COUNTS, "The margin of the margin rule, in gripper position counts.", low=0.0,
        high=MAX_MARGIN_COUNTS, unit="counts")
    device: str = setting("auto", "auto (CUDA where torch sees a GPU), cpu or cuda.", choices=DEVICES,
                          identity=False)
    threads: int = setting(2, "CPU threads for torch.", low=1, high=256, identity=False)

    @property
    def image_size(self) -> tuple[int, int]:
        px = self.image_px or DEFAULT_IMAGE_PX[self.backbone]
        return (px, px)

    @property
    def encoder_input(self) -> EncoderInput:
        return EncoderInput(self.input)

    @property
    def velocity(self) -> FedVelocity:
        return FedVelocity(self.fed_velocity)

    @property
    def targets(self):  # noqa: ANN201 - collect.labels.TargetSettings, imported here: it needs numpy
        """The rule the targets are computed with (`gripkit.dataset.labels`)."""
        from gripkit.dataset.labels import TargetSettings

        return TargetSettings.parse(self.target_rule, self.target_margin_counts)

    @property
    def augmentation(self) -> Augment:
        return Augment(self.augment)

    def check(self) -> None:
        """Every value in its range; `UsageError` naming the setting otherwise (`gripkit train` checks its flags
        first)."""
        check_group(self, lambda name: f"training setting {name}")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["image_size"] = list(self.image_size)
        return out

    def identity(self) -> dict[str, Any]:
        """The settings that make a run what it is (a resumed run must have the same), defaults resolved."""
        out = {spec.name: getattr(self, spec.name) for spec in specs(TrainConfig) if _identity(spec.name)}
        return {**out, "image_px": self.image_size[0]}


def _identity(name: str) -> bool:
    return next(f for f in fields(TrainConfig) if f.name == name).metadata["identity"]


def declared() -> tuple[Param, ...]:
    """The spec of every setting, in declaration order."""
    return specs(TrainConfig)


def default_of(name: str) -> Any:
    default = spec_of(TrainConfig, name).default
    return None if default is None else default
