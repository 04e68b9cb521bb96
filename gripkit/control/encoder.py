"""Tactile frames → embeddings with onnxruntime, without the training stack.

Preprocessing is the reference's: RGB frame → resize to the bundle's image size (224×224) → 0..1 →
(x − mean) / std (mean 0, std 0.2 in the paper; both from the bundle) → NCHW float32. A bundle trained on the
frame minus the sensor's no-contact reference (`EncoderInput.DIFFERENCE`) subtracts the reference, resized
and scaled the same way, before normalising. The frames of all agents go through the model in ONE batched
call, in the fixed agent order of the weights. `Preprocessing` is that step alone: training
(`gripkit.train`) prepares its inputs with the same object, not a copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter

import cv2
import numpy as np
import onnxruntime as ort

from gripkit.control.bundle.checks import encoder_output_size
from gripkit.control.bundle.contents import WeightsBundle
from gripkit.control.encoder_input import EncoderInput
from gripkit.errors import ConfigError, UsageError, one_line

GPU_PROVIDERS = ("CUDAExecutionProvider", "ROCMExecutionProvider", "CoreMLExecutionProvider")
"""onnxruntime providers used before the CPU where the installed build has them (onnxruntime-gpu etc.)."""


@dataclass(frozen=True)
class Preprocessing:
    """Frame → network input: resize with `cv2.INTER_AREA` (antialiased) to (height, width), then per channel
    (pixel/255 − mean)/std, NCHW float32; with `EncoderInput.DIFFERENCE`, (pixel/255 − reference/255 −
    mean)/std. Split in two (`resize`, `normalise`) so that training can keep resized uint8 frames in memory
    and normalise each batch with this same code; a reference enters `normalise` as its `offsets` (one
    array per sensor, made once by `reference_offsets`)."""

    image_size: tuple[int, int] = (224, 224)
    mean: tuple[float, ...] = (0.0,)
    std: tuple[float, ...] = (0.2,)
    input: EncoderInput = EncoderInput.FRAME
    _scale: np.ndarray = field(init=False, repr=False, compare=False)
    _offset: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        object.__setattr__(self, "input", EncoderInput(self.input))
        mean = np.asarray(self.mean, dtype=np.float32).reshape(-1)
        std = np.asarray(self.std, dtype=np.float32).reshape(-1)
        # x_norm = (pixel/255 − mean)/std = pixel·scale − offset, per channel (CHW: long inner loops)
        object.__setattr__(self, "_scale", (1.0 / (255.0 * std)).reshape(-1, 1, 1))
        object.__setattr__(self, "_offset", (mean / std).reshape(-1, 1, 1))

    def resize(self, image: np.ndarray, i: int = 0, what: str = "frame") -> np.ndarray:
        """One RGB uint8 frame (any size) at the network's size, still uint8 HWC; frame `i` names it in errors."""
        if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3):
            shape = getattr(image, "shape", type(image).__name__)
            raise UsageError(f"encoder {what} {i + 1} must be an RGB image (H, W, 3), got {shape}")
        if image.dtype != np.uint8:
            raise UsageError(f"encoder {what} {i + 1} must be uint8 RGB, got dtype {image.dtype}")
        height, width = self.image_size
        if image.shape[:2] != (height, width):
            image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        return image

    @property
    def needs_references(self) -> bool:
        return self.input is EncoderInput.DIFFERENCE

    def reference_offsets(self, references: Sequence[np.ndarray]) -> np.ndarray:
        """No-contact references (any size) → what `normalise` subtracts for each: (n, 3, H, W) float32,
        reference·scale + mean/std."""
        height, width = self.image_size
        out = np.empty((len(references), 3, height, width), np.float32)
        for i, reference in enumerate(references):
            out[i] = self.resize(reference, i, "reference").transpose(2, 0, 1)
            out[i] *= self._scale
            out[i] += self._offset
        return out

    def normalise(
        self, resized: Sequence[np.ndarray] | np.ndarray, out: np.ndarray | None = None,
        offsets: Sequence[np.ndarray] | np.ndarray | None = None,
    ) -> np.ndarray:
        """Resized uint8 HWC frames → (n, 3, H, W) float32 network input (into `out` if given); for a
        difference input `offsets` holds each frame's reference (`reference_offsets`)."""
        if self.needs_references and offsets is None:
            raise UsageError(
                "this encoder takes the frame minus each sensor's no-contact reference, and no reference was given"
            )
        height, width = self.image_size
        n = len(resized)
        batch = out if out is not None else np.empty((n, 3, height, width), np.float32)
        for i in range(n):
            batch[i] = resized[i].transpose(2, 0, 1)
            batch[i] *= self._scale
            batch[i] -= self._offset if offsets is None or not self.needs_references else offsets[i]
        return batch

    def __call__(
        self, images: Sequence[np.ndarray], out: np.ndarray | None = None,
        references: Sequence[np.ndarray] | None = None,
    ) -> np.ndarray:
        """RGB uint8 frames (any size) → (n, 3, H, W) float32 network input; `references`, one per frame,
        for a difference input."""
        offsets = None if references is None or not self.needs_references else self.reference_offsets(references)
        return self.normalise([self.resize(image, i) for i, image in enumerate(images)], out, offsets)


def execution_providers() -> list[str]:
    """A GPU provider of the installed onnxruntime first where there is one, the CPU always last."""
    available = set(ort.get_available_providers())
    return [p for p in GPU_PROVIDERS if p in available] + ["CPUExecutionProvider"]


class TactileEncoder:
    """An ONNX encoder with its preprocessing; `encode` maps one frame per agent to (agents, M)."""

    def __init__(
        self,
        onnx_model: bytes,
        *,
        agents: int,
        embedding_size: int,
        image_size: tuple[int, int] = (224, 224),
        norm_mean: Sequence[float] = (0.0,),
        norm_std: Sequence[float] = (0.2,),
        threads: int = 1,
        source: str = "encoder",
        encoder_input: EncoderInput | str = EncoderInput.FRAME,
    ) -> None:
        if threads not in (1, 2):
            raise UsageError(f"encoder threads must be 1 or 2, got {threads}")
        self.agents = agents
        self.embedding_size = embedding_size
        self.preprocessing = Preprocessing(image_size, tuple(norm_mean), tuple(norm_std), EncoderInput(encoder_input))
        self._offsets: np.ndarray | None = None
        self.image_size = self.preprocessing.image_size
        self.source = source
        # the one check before onnxruntime sees the graph: operators, tensor data and computed sizes (a graph
        # is a program: it could allocate gigabytes or loop for ever); the output's M is checked after the probe
        encoder_output_size(onnx_model, source, image_size=self.image_size)
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(onnx_model, options, providers=execution_providers())
        except Exception as exc:
            raise ConfigError(f"{source}: the encoder cannot be loaded by onnxruntime ({one_line(exc)})") from exc
        self.provider: str = self._session.get_providers()[0]
        self._input = self._session.get_inputs()[0].name
        self._output = self._session.get_outputs()[0].name
        height, width = self.image_size
        self._buffer = np.zeros((agents, 3, height, width), dtype=np.float32)
        probe = self._run(self._buffer)
        if probe.shape != (agents, embedding_size):
            raise ConfigError(
                f"{source}: the encoder maps {agents} frame(s) to shape {probe.shape}, but the MPC expects "
                f"({agents}, {embedding_size}) (embedding size M={embedding_size})"
            )

    @classmethod
    def from_bundle(cls, bundle: WeightsBundle, *, threads: int = 1) -> TactileEncoder:
        """The bundle's encoder with its preprocessing, checked against the MPC's embedding size."""
        return cls(
            bundle.encoder_onnx,
            agents=bundle.agents,
            embedding_size=bundle.embedding_size,
            image_size=bundle.image_size,
            norm_mean=bundle.norm_mean,
            norm_std=bundle.norm_std,
            threads=threads,
            source=bundle.source,
            encoder_input=bundle.encoder_input,
        )

    @property
    def needs_references(self) -> bool:
        """Whether it encodes the frame minus each sensor's no-contact reference (`set_references` first)."""
        return self.preprocessing.needs_references

    def set_references(self, references: Sequence[np.ndarray]) -> None:
        """Each sensor's no-contact reference, in the order frames will come (agent order; for a single-agent
        model on each gripper, gripper order), resized and scaled once for every later call."""
        if not references:
            raise UsageError(f"{self.source}: set_references needs one no-contact reference per sensor")
        self._offsets = self.preprocessing.reference_offsets(list(references))

    def preprocess(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """The network input for `images` (RGB uint8, any size): (len(images), 3, H, W) float32."""
        return self.preprocessing.normalise(
            [self.preprocessing.resize(image, i) for i, image in enumerate(images)], None, self._offsets_for(images)
        )

    def _offsets_for(self, images: Sequence[np.ndarray]) -> np.ndarray | None:
        if not self.needs_references:
            return None
        if self._offsets is None:
            raise UsageError(
                f"{self.source} encodes the frame minus each sensor's no-contact reference, and none was taken "
                "(the loop takes them before the controller starts; replay uses the trial's)"
            )
        if len(self._offsets) != len(images):
            raise UsageError(
                f"{self.source}: {len(images)} frame(s) for {len(self._offsets)} no-contact reference(s)"
            )
        return self._offsets

    def _fill(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Preprocess into the preallocated batch (reused by the next call)."""
        out = self._buffer if len(images) == self.agents else None
        resized = [self.preprocessing.resize(image, i) for i, image in enumerate(images)]
        return self.preprocessing.normalise(resized, out, self._offsets_for(images))

    def tick_ms(self, repeats: int = 5) -> float:
        """Median time (ms) of one control tick's encoding on this machine: all agents' frames, one call."""
        height, width = self.image_size
        frames = [np.zeros((height, width, 3), np.uint8)] * self.agents
        kept = self._offsets
        if self.needs_references and kept is None:
            self.set_references(frames)  # the cost does not depend on the reference
        samples = []
        try:
            for _ in range(max(1, repeats)):
                start = perf_counter()
                self.encode(frames)
                samples.append(perf_counter() - start)
        finally:
            self._offsets = kept
        return 1000.0 * float(np.median(samples))

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """One frame per agent, in agent order → embeddings (agents, M) float64, in one batched call."""
        if len(images) != self.agents:
            raise UsageError(f"the encoder takes {self.agents} frame(s) (one per agent), got {len(images)}")
        return self._run(self._fill(images))

    def encode_batch(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Any number of frames in one call → (len(images), M); a single-agent model run on each gripper."""
        if not images:
            raise UsageError("encode_batch needs at least one frame")
        return self._run(self._fill(images))

    def _run(self, batch: np.ndarray) -> np.ndarray:
        """The model on a preprocessed batch; any failure of the model is a one-line `ConfigError`."""
        try:
            (out,) = self._session.run([self._output], {self._input: batch})
            return np.asarray(out, dtype=np.float64)
        except Exception as exc:
            raise ConfigError(
                f"{self.source}: the encoder fails on {batch.shape[0]} frame(s) of shape {batch.shape[1:]} "
                f"({one_line(exc)})"
            ) from exc
