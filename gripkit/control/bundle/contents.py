"""The weights bundle in memory: its fields, the names of the arrays a weights file holds, and the runtime's size
limits. Loading and saving are `weights.py`'s, the value checks `checks.py`'s; both read these names here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gripkit.control.defaults import ControllerKind
from gripkit.control.paper import PAPER_CONSTANTS  # noqa: F401 - read from here by the demo weights and the layer

KINDS = (ControllerKind.SINGLE, ControllerKind.TWO_AGENT)
"""The learned kinds a weights file may hold."""
SCALARS = ("dt", "Q_v", "Q_a", "P", "eps")
BOUNDS = ("a_max", "v_max", "p_min", "p_max")
TWO_AGENT_ONLY = ("C_f", "L_qc", "alpha")
REQUIRED = (
    "kind",
    "horizon",
    *SCALARS,
    "A_f",
    "L_q",
    "encoder_onnx",
    "image_size",
    "norm_mean",
    "norm_std",
    "model_card",
)
OPTIONAL = ("encoder_input",)
"""Absent in bundles of frame-fed encoders (and of older gripkits): "frame"."""
KNOWN = (*REQUIRED, *TWO_AGENT_ONLY, *BOUNDS, *OPTIONAL)
CARD_KEYS = ("agent_order", "sensor_serials", "image_size", "normalisation", "training_data_hash", "created", "notes")

MAX_HORIZON = 100
"""The runtime is sized for horizons up to this (10 s at 10 Hz; the paper uses 15): a longer one is refused."""
MAX_EMBEDDING_SIZE = 128
"""The runtime is sized for embeddings up to this (the paper uses 20): a larger M is refused."""
MAX_IMAGE_PX = 4096
"""Largest encoder image side accepted (the paper feeds 224×224)."""


INPUT_NAME = "image"
OUTPUT_NAME = "embedding"
"""The names gripkit gives its own encoders' ONNX input and output (the runtime runs whatever a model declares)."""


@dataclass(frozen=True, eq=False)
class WeightsBundle:
    """Everything the controller runtime needs, as loaded from (or to be saved to) a weights file."""

    kind: str
    dt: float
    horizon: int
    Q_v: float
    Q_a: float
    P: float
    eps: float
    A_f: np.ndarray
    L_q: np.ndarray
    encoder_onnx: bytes
    model_card: dict[str, Any]
    C_f: np.ndarray | None = None
    L_qc: np.ndarray | None = None
    alpha: float | None = None
    a_max: float | None = None
    v_max: float | None = None
    p_min: float | None = None
    p_max: float | None = None
    image_size: tuple[int, int] = (224, 224)
    norm_mean: tuple[float, ...] = (0.0,)
    norm_std: tuple[float, ...] = (0.2,)
    encoder_input: str = "frame"
    """What the encoder is fed (`EncoderInput`): the frame, or the frame minus the sensor's no-contact reference."""
    source: str = field(default="weights bundle", compare=False)

    @property
    def agents(self) -> int:
        """1 for a single-agent bundle, 2 for a two-agent one."""
        return 2 if self.kind == ControllerKind.TWO_AGENT else 1

    @property
    def embedding_size(self) -> int:
        """M, the length of one agent's tactile embedding."""
        return int(self.A_f.shape[0])
