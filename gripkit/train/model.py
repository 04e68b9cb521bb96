"""The trained model: image backbone → MLP head → embedding f, then the MPC layer → predicted openings.

The head is the paper's (Sec. III-B, Table II): a two-layer MLP, hidden 128, ReLU, output M, with the authors'
dropout 0.15 before the output. Its hidden layers are normalised per sample (layer norm) by default: the
authors' batch norm made the validation error on simulated frames swing between 1.2 and 3.7 mm from epoch to
epoch (its running statistics are not the held-out trials'), and no normalisation at all learnt real frames
slowly at the paper's learning rate. `--head-norm batch` is the authors' choice. One encoder serves every
agent (the paper's shared encoder); the agents' frames go through it in one batch, in the fixed agent order.
"""

from __future__ import annotations

import torch
from torch import nn

from gripkit.train.layer import MPCLayer

HIDDEN = 128
DROPOUT = 0.15
TERMINAL_WEIGHT = 3.0
"""S of the paper's loss: MSE(S·ŷᵀ, S·yᵀ) on the last predicted opening."""


def _norm(kind: str) -> nn.Module:
    return {"layer": nn.LayerNorm, "batch": nn.BatchNorm1d}[kind](HIDDEN) if kind != "none" else nn.Identity()


class SeededDropout(nn.Module):
    """Dropout whose masks come from its own CPU generator, whatever device the model is on: a CUDA run draws
    the same masks as a CPU run of the same seed, and a checkpoint carries the generator's state."""

    def __init__(self, p: float, seed: int = 0) -> None:
        super().__init__()
        self.p = p
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = torch.rand(x.shape, generator=self.generator) >= self.p
        return x * keep.to(device=x.device, dtype=x.dtype) / (1.0 - self.p)


class Head(nn.Sequential):
    def __init__(self, features: int, embedding_size: int, norm: str = "layer", *, seed: int = 0) -> None:
        super().__init__(
            nn.Linear(features, HIDDEN),
            _norm(norm),
            nn.ReLU(),
            nn.Linear(HIDDEN, HIDDEN),
            _norm(norm),
            nn.ReLU(),
            SeededDropout(DROPOUT, seed),
            nn.Linear(HIDDEN, embedding_size),
        )

    @property
    def dropout(self) -> SeededDropout:
        return next(m for m in self if isinstance(m, SeededDropout))


class Encoder(nn.Module):
    """Backbone + head: (B, 3, H, W) normalised images → (B, M). What is exported to ONNX."""

    def __init__(self, backbone: nn.Module, head: Head) -> None:
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(images))


class TactileModel(nn.Module):
    """Head (and, when trained end to end, the backbone) plus the MPC layer.

    `forward` takes per-agent inputs (B, agents, ...) — images (B, agents, 3, H, W) when `backbone` is given,
    cached features (B, agents, F) otherwise — with openings p and command velocities v (B, agents), and
    returns the predicted openings (B, agents, N), mm."""

    def __init__(self, head: Head, layer: MPCLayer, backbone: nn.Module | None = None) -> None:
        super().__init__()
        self.head = head
        self.layer = layer
        self.backbone = backbone

    def embed(self, inputs: torch.Tensor) -> torch.Tensor:
        batch, agents = inputs.shape[:2]
        flat = inputs.reshape(batch * agents, *inputs.shape[2:])
        if self.backbone is not None:
            flat = self.backbone(flat)
        return self.head(flat).reshape(batch, agents, -1)

    def forward(self, inputs: torch.Tensor, p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        f = self.embed(inputs).to(self.layer.A_f.dtype)
        return self.layer(f, p, v)


def paper_loss(openings: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Σ over agents of MSE(trajectory, target over the horizon) + MSE(S·last, S·target), S = 3 (Sec. III-B).

    `openings` (B, agents, N), `target` (B, agents)."""
    expanded = target.unsqueeze(-1).expand_as(openings)
    per_agent = ((openings - expanded) ** 2).mean(dim=(0, 2))
    terminal = ((TERMINAL_WEIGHT * (openings[..., -1] - target)) ** 2).mean(dim=0)
    return (per_agent + terminal).sum()
