"""Where training runs: `--device auto` takes CUDA where torch sees a GPU, else the CPU; `cuda` without one is
refused before anything is loaded. The card records what ran, by name."""

from __future__ import annotations

import torch

from gripkit.errors import UsageError


def resolve_device(asked: str) -> torch.device:
    """The torch device for `--device auto|cpu|cuda`."""
    if asked == "cpu":
        return torch.device("cpu")
    available = torch.cuda.is_available()
    if asked == "cuda" and not available:
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise UsageError(
            f"the device cuda: torch {torch.__version__} ({build}) sees no CUDA device here; use the device cpu",
            settings=("the device cuda", "the device cpu"),
        )
    return torch.device("cuda") if available else torch.device("cpu")


def describe_device(device: torch.device) -> dict[str, str]:
    """What the model card says about the device: its type and the GPU's name."""
    if device.type == "cuda":
        return {"type": "cuda", "name": torch.cuda.get_device_name(device), "torch": torch.__version__}
    return {"type": "cpu", "name": "cpu", "torch": torch.__version__}


def deterministic(device: torch.device) -> None:
    """Full float32 on a GPU (no TF32): a CUDA run then agrees with a CPU run of the same seed to rounding."""
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
        torch.backends.cudnn.benchmark = False
