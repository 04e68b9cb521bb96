"""Export a trained run into the weights bundle the runtime loads (`gripkit.control.bundle.weights.save_weights`).

The encoder is the fused backbone + head as ONE ONNX file (weights inside, no external data; dynamic batch),
checked against torch on real frames of the data through the runtime's own `TactileEncoder` before anything
is written. The model card records where the weights came from and how they did on validation.
"""

from __future__ import annotations

import io
import warnings
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from gripkit.control.bundle.contents import INPUT_NAME, OUTPUT_NAME, WeightsBundle
from gripkit.control.bundle.weights import save_weights
from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder import TactileEncoder
from gripkit.errors import TrainingError
from gripkit.train.features import file_digest
from gripkit.train.metrics import verdict
from gripkit.train.model import Encoder
from gripkit.train.trainer import TrainedRun

ONNX_OPSET = 17
ONNX_ATOL = 1e-4
ONNX_RTOL = 1e-3


def encoder_onnx(encoder: Encoder, image_size: tuple[int, int]) -> bytes:
    """The encoder as ONNX bytes: (batch, 3, H, W) float32 → (batch, M), eval mode, weights embedded."""
    encoder.eval()
    example = torch.zeros(2, 3, *image_size)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice: it is the one that
        # writes a single self-contained file without onnxscript
        torch.onnx.export(
            encoder,
            (example,),
            buffer,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            opset_version=ONNX_OPSET,
            dynamo=False,
        )
    return buffer.getvalue()


def check_onnx(onnx_bytes: bytes, encoder: Encoder, run: TrainedRun) -> float:
    """Max |ONNX − torch| over real frames of the data, fed through the runtime's preprocessing; refuses a
    mismatch (the bundle would then not be the model that was validated)."""
    frames, references = run.probe.frames, run.probe.references
    runtime = TactileEncoder(
        onnx_bytes,
        agents=1,
        embedding_size=run.config.embedding_size,
        image_size=run.preprocessing.image_size,
        norm_mean=run.preprocessing.mean,
        norm_std=run.preprocessing.std,
        source="exported encoder",
        encoder_input=run.preprocessing.input,
    )
    if references is not None:
        runtime.set_references(references)
    got = runtime.encode_batch(frames)
    with torch.no_grad():
        expected = encoder(torch.from_numpy(run.preprocessing(frames, references=references))).double().numpy()
    worst = float(np.max(np.abs(got - expected)))
    if not np.allclose(got, expected, atol=ONNX_ATOL, rtol=ONNX_RTOL):
        raise TrainingError(
            f"the exported ONNX encoder differs from the trained one by {worst:.3g} on real frames; nothing written"
        )
    return worst


def build_bundle(run: TrainedRun) -> tuple[WeightsBundle, float]:
    """The weights bundle of a trained run, and the ONNX-vs-torch difference it was checked to."""
    model = run.model
    encoder = Encoder(run.backbone, model.head).cpu()
    onnx_bytes = encoder_onnx(encoder, run.preprocessing.image_size)
    difference = check_onnx(onnx_bytes, encoder, run)
    c = model.layer.constants
    arrays = model.layer.arrays()
    source = run.sources[0]
    two = run.config.kind == ControllerKind.TWO_AGENT
    card = {
        "agent_order": [f"agent {i}" for i in range(1, c.agents + 1)],
        "sensor_serials": _card_serials(source, two),
        "image_size": list(run.preprocessing.image_size),
        "normalisation": {"mean": list(run.preprocessing.mean), "std": list(run.preprocessing.std)},
        "training_data_hash": run.train.data_hash,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "notes": _notes(run),
        "trained_by": "gripkit train",
        "kind": run.config.kind,
        "backbone": run.config.backbone,
        "backbone_weights": _backbone_record(run),
        "epochs": len(run.history),
        "seed": run.config.seed,
        "config": run.config.to_json(),
        "targets": run.config.targets.to_json(),
        "datasets": [str(s.path) for s in run.sources],
        "simulated_data": all(s.simulated for s in run.sources),
        "split": run.split.to_json(),
        "samples": {"train": len(run.train), "validation": len(run.val)},
        "validation": run.metrics,
        "verdict": verdict(run.metrics).to_json(),
        "exported_epoch": run.exported_epoch,
        "stopped_early": run.stopped_early,
        "device": run.device,
        "preprocessing": {"input": run.preprocessing.input.value},
        "onnx_max_difference": difference,
    }
    bundle = WeightsBundle(
        kind=run.config.kind,
        dt=c.dt,
        horizon=c.horizon,
        Q_v=c.Q_v,
        Q_a=c.Q_a,
        P=c.P,
        eps=c.eps,
        A_f=np.asarray(arrays["A_f"]),
        L_q=np.asarray(arrays["L_q"]),
        C_f=np.asarray(arrays["C_f"]) if two else None,
        L_qc=np.asarray(arrays["L_qc"]) if two else None,
        alpha=float(arrays["alpha"]) if two else None,
        encoder_onnx=onnx_bytes,
        image_size=run.preprocessing.image_size,
        norm_mean=tuple(run.preprocessing.mean),
        norm_std=tuple(run.preprocessing.std),
        encoder_input=run.preprocessing.input.value,
        model_card=card,
        source="trained bundle",
    )
    return bundle, difference


def _card_serials(source, two: bool) -> list[str]:  # noqa: ANN001
    """The sensors a model learnt from, in agent order. A single-agent model learnt from both sensors of a rig
    is bound to neither; a dataset that did not record its serials binds to none."""
    if not all(source.sensor_serials) or (not two and source.agents != 1):
        return []
    return list(source.sensor_serials)


def _backbone_record(run: TrainedRun) -> dict | None:
    if run.backbone_file is None:
        return None
    path = Path(run.backbone_file)
    return {"file": path.name, "sha256": file_digest(path)}


def _notes(run: TrainedRun) -> str:
    where = "simulated frames" if all(s.simulated for s in run.sources) else "recorded frames"
    text = (f"trained by gripkit train on {where} ({len(run.train)} samples, {len(run.history)} epochs, "
            f"weights of epoch {run.exported_epoch}).")
    if all(s.simulated for s in run.sources):
        text += " Simulated tactile images are plausible, not photometric: this model will not transfer to a real Mini."
    return text


def export(run: TrainedRun, out: Path) -> tuple[Path, float]:
    """Write the bundle atomically (refusing an invalid one); return its path and the ONNX check's difference."""
    bundle, difference = build_bundle(run)
    return save_weights(out, bundle), difference
