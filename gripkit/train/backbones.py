"""Image backbones: a compact CNN trained end to end, and frozen ImageNet ResNets loaded from a local file.

The ResNets are written here (no torchvision: its PyPI build does not import beside a CPU torch wheel) with
torchvision's parameter names, so an ImageNet checkpoint (`resnet152-394f9c45.pth` and the like) loads
as is, with `torch.load(weights_only=True)`: tensors only, nothing unpickled. Nothing is downloaded: the file
comes from `--backbone-weights` or torch's own local cache (`torch.hub.get_dir()/checkpoints`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from gripkit.errors import ConfigError, UsageError, one_line
from gripkit.train.settings import BACKBONES

GROUPS = 8


class SmallCNN(nn.Module):
    """A 4×4 stride-4 stem and three stride-2 3×3 convolutions (16–128 channels, group norm, ReLU), then a
    global average: 128 features. The stem takes 4×4 patches at once: at 112 px it is ~3.5× faster on this
    CPU than a stride-2 first layer, whose full-resolution activations dominate the cost. Group norm, not
    batch norm: it has no running statistics that differ from the held-out trials' (see `model`)."""

    features = 128

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = (3, 16, 32, 64, 128)
        for i, (c_in, c_out) in enumerate(zip(channels, channels[1:], strict=False)):
            conv = nn.Conv2d(c_in, c_out, 4, stride=4, bias=False) if i == 0 else nn.Conv2d(
                c_in, c_out, 3, stride=2, padding=1, bias=False
            )
            layers += [conv, nn.GroupNorm(GROUPS, c_out), nn.ReLU(inplace=True)]
        self.body = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x.contiguous(memory_format=torch.channels_last))


class _Basic(nn.Module):
    expansion = 1

    def __init__(self, c_in: int, width: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, width, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _shortcut(c_in, width, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + (x if self.downsample is None else self.downsample(x)))


class _Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, c_in: int, width: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, width * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(width * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _shortcut(c_in, width * 4, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + (x if self.downsample is None else self.downsample(x)))


def _shortcut(c_in: int, c_out: int, stride: int) -> nn.Module | None:
    if stride == 1 and c_in == c_out:
        return None
    return nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))


class ResNet(nn.Module):
    """He et al.'s ResNet without its classifier: (B, 3, H, W) → (B, 512·expansion) pooled features."""

    def __init__(self, block: type[_Basic] | type[_Bottleneck], depths: tuple[int, int, int, int]) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        c_in = 64
        for i, (depth, width) in enumerate(zip(depths, (64, 128, 256, 512), strict=True)):
            blocks = []
            for j in range(depth):
                blocks.append(block(c_in, width, 2 if (j == 0 and i > 0) else 1))
                c_in = width * block.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
        self.features = c_in
        self.avgpool = nn.AdaptiveAvgPool2d(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)


@dataclass(frozen=True)
class BackboneSpec:
    name: str
    build: Callable[[], nn.Module]
    frozen: bool
    checkpoint_prefix: str | None = None
    """torchvision's file name prefix in torch's cache, e.g. "resnet152-" for resnet152-394f9c45.pth."""
    imagenet_file: str | None = None
    """The ImageNet file torchvision's `weights="IMAGENET1K_V1"` saves in its cache (another version, with the
    same prefix and layout, loads as well)."""


SPECS = {
    "small": BackboneSpec("small", SmallCNN, frozen=False),
    "resnet18": BackboneSpec("resnet18", lambda: ResNet(_Basic, (2, 2, 2, 2)), True, "resnet18-",
                             "resnet18-f37072fd.pth"),
    "resnet152": BackboneSpec("resnet152", lambda: ResNet(_Bottleneck, (3, 8, 36, 3)), True, "resnet152-",
                              "resnet152-394f9c45.pth"),
}
TORCHVISION_URL = "https://download.pytorch.org/models/"
"""Where torchvision fetches those files (named in the error; gripkit itself never downloads)."""


def torch_cache_dir() -> Path:
    """Where torchvision keeps downloaded weights: $TORCH_HOME/hub/checkpoints (~/.cache/torch/hub/checkpoints)."""
    return Path(torch.hub.get_dir()) / "checkpoints"


def spec(name: str) -> BackboneSpec:
    if name not in SPECS:
        raise UsageError(f"the backbone {name!r} is not one of {', '.join(BACKBONES)}", settings=("the backbone",))
    return SPECS[name]


def find_checkpoint(name: str, given: Path | None) -> Path:
    """The ImageNet weights of a frozen backbone: the file given, else torch's local cache; never a download."""
    if given is not None:
        if not given.is_file():
            raise ConfigError(f"the backbone weights {given}: no such file", settings=("backbone weights",))
        return given
    wanted = spec(name)
    cache = torch_cache_dir()
    found = sorted(cache.glob(f"{wanted.checkpoint_prefix}*.pth")) if cache.is_dir() else []
    if not found:
        raise ConfigError(
            f"the backbone {name} needs its ImageNet weights, torchvision's {wanted.imagenet_file} "
            f"({TORCHVISION_URL}{wanted.imagenet_file}): put it in {cache} or give its path as the backbone weights; "
            "nothing is downloaded", settings=("the backbone", "backbone weights"),
        )
    exact = [p for p in found if p.name == wanted.imagenet_file]
    return (exact or found)[-1]


def load_frozen(name: str, path: Path) -> Frozen:
    """A frozen backbone with its ImageNet weights from `path` (tensors only); `ConfigError` naming the file."""
    model = spec(name).build()
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ConfigError(f"backbone weights {path}: cannot be read as a torch checkpoint ({one_line(exc)})") from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ConfigError(f"backbone weights {path}: not a state dict of tensors")
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}  # the ImageNet classifier is not used
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    wrong = [k for k in expected if k in state and getattr(state[k], "shape", None) != expected[k].shape]
    if missing or unexpected or wrong:
        what = (
            f"missing {missing[0]}" if missing else f"unexpected {unexpected[0]}" if unexpected
            else f"{wrong[0]} has shape {tuple(state[wrong[0]].shape)}, expected {tuple(expected[wrong[0]].shape)}"
        )
        raise ConfigError(
            f"backbone weights {path}: not {name} weights "
            f"({what}; {len(missing)} missing, {len(unexpected)} unexpected, {len(wrong)} of another shape)"
        )
    model.load_state_dict(state)
    return Frozen(model)


class Frozen(nn.Module):
    """A backbone with no gradients that stays in eval mode whatever `.train()` is called on its parent, so its
    batch-norm statistics never drift (LeTac's code calls `.train()` on the whole encoder)."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        for parameter in inner.parameters():
            parameter.requires_grad_(False)
        self.inner = inner.eval()
        self.features = inner.features

    def train(self, mode: bool = True) -> Frozen:
        super().train(mode)
        self.inner.eval()
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.inner(x)
