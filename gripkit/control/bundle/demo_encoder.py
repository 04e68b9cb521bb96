"""A small hand-built ONNX encoder (no training) for the demo bundle: a contact level and filler features.

It is the demo controller's "vision": `demo_weights.init_weights` ships it, and the tests use it wherever a real
ONNX model is needed without a training run.
"""

from __future__ import annotations

import numpy as np

from gripkit.control.bundle.contents import INPUT_NAME, OUTPUT_NAME


def demo_encoder_onnx(embedding_size: int, *, seed: int = 0, contact_target: float = 1.0) -> bytes:
    """A small hand-built ONNX encoder (no training) for `init_weights`: (B, 3, 224, 224) → (B, M).

    Component 1 — contact level minus `contact_target`: average-pool 32×32 at stride 8 (wider than the
    marker pitch, so the dots average out), chromaticity c = rgb / (r+g+b) per pooled cell (gel shading
    from the vignette and the sensor's colour gains cancel), then 100 × the RMS deviation of c from its
    frame mean. A uniform gel gives ≈ 0; the red/blue rims and lighter interior of a pressed object
    raise it, more for deeper and larger contacts. Components 2..M: seeded random linear projections
    (scale 0.05) of the pooled colours averaged to 5×5, a stand-in for the learned features.
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    extra = embedding_size - 1
    weights = (rng.standard_normal((75, extra)) * 0.05 / np.sqrt(75.0)).astype(np.float32)
    consts = {
        "eps": np.array(1e-3, np.float32),
        "hundred": np.array(100.0, np.float32),
        "target": np.array(contact_target, np.float32),
        "axis_c": np.array([1], np.int64),
        "axis_out": np.array([1], np.int64),
        "proj_w": weights,
        "proj_b": np.zeros(extra, np.float32),
    }
    nodes = [
        # 32×32 windows at stride 8, computed as 8×8 blocks then 4×4 of them (the same averages, cheaper)
        helper.make_node("AveragePool", [INPUT_NAME], ["blocks"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("AveragePool", ["blocks"], ["pooled"], kernel_shape=[4, 4], strides=[1, 1]),
        helper.make_node("ReduceSum", ["pooled", "axis_c"], ["intensity"], keepdims=1),
        helper.make_node("Add", ["intensity", "eps"], ["intensity_eps"]),
        helper.make_node("Div", ["pooled", "intensity_eps"], ["chroma"]),
        helper.make_node("ReduceMean", ["chroma"], ["chroma_mean"], axes=[2, 3], keepdims=1),
        helper.make_node("Sub", ["chroma", "chroma_mean"], ["deviation"]),
        helper.make_node("Mul", ["deviation", "deviation"], ["deviation_sq"]),
        helper.make_node("ReduceMean", ["deviation_sq"], ["mean_sq"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Sqrt", ["mean_sq"], ["rms"]),
        helper.make_node("Mul", ["rms", "hundred"], ["contact"]),
        helper.make_node("Sub", ["contact", "target"], ["contact_error"]),
        helper.make_node("Unsqueeze", ["contact_error", "axis_out"], ["contact_column"]),
        helper.make_node("AveragePool", ["pooled"], ["coarse"], kernel_shape=[5, 5], strides=[5, 5]),
        helper.make_node("Flatten", ["coarse"], ["coarse_flat"], axis=1),
        helper.make_node("Gemm", ["coarse_flat", "proj_w", "proj_b"], ["features"]),
        helper.make_node("Concat", ["contact_column", "features"], [OUTPUT_NAME], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        "gripkit_demo_encoder",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["batch", 3, 224, 224])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["batch", embedding_size])],
        initializer=[numpy_helper.from_array(value, name) for name, value in consts.items()],
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", 17)],
        producer_name="gripkit",
        doc_string="gripkit demo encoder: contact level (chroma spread) minus target; not trained",
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model.SerializeToString()
