"""What an encoder's ONNX graph may hold, checked before onnxruntime builds a session from it or runs it.

A weights file is something a lab downloads or is sent, and its graph is a program: onnxruntime allocates what
the graph's shapes say and runs a loop as many times as its trip count says. A 20 KB graph expanding to 25000²
floats took 2.6 GB in `weights info`; a `Loop` of 10^12 trips never ended. So a graph may hold only the operators
gripkit's exporter (`gripkit.train.export`) and the demo encoder write, no subgraphs, sparse or external tensors,
no more tensor data than the file itself holds, and every tensor it computes must have a size known from the
declared input (frames fixed at the runtime's batch and image size) within `MAX_TENSOR_ELEMENTS` each and
`MAX_ACTIVATION_ELEMENTS` together: that bound on declared sizes is the runtime's memory cap.
"""

from __future__ import annotations

import math
from typing import Any

from gripkit.errors import ConfigError, one_line

ALLOWED_OPS = frozenset({
    # the exporter's backbones and heads (small CNN with group norm, ResNets, layer/batch norm heads)
    "Conv", "Relu", "MaxPool", "GlobalAveragePool", "BatchNormalization", "InstanceNormalization",
    "LayerNormalization", "Gemm", "MatMul", "Flatten", "Reshape", "Shape", "Constant", "Identity", "Add", "Mul",
    # the demo encoder (`demo_encoder.py`)
    "AveragePool", "ReduceSum", "ReduceMean", "Div", "Sub", "Sqrt", "Unsqueeze", "Concat",
    # shape arithmetic other torch versions write around Flatten and Reshape
    "Gather", "Squeeze",
})
"""Operators of the default ONNX domain an encoder may use: no control flow (Loop, Scan, If), nothing that
makes a tensor of a size given as data (ConstantOfShape, Expand, Tile, Range, Resize, Pad)."""

MAX_TENSOR_ELEMENTS = 2**26
"""Any one tensor the graph computes, at the runtime's batch: 64 Mi elements (256 MB of float32). A ResNet-152's
largest activation for two 224×224 frames is 1.6 Mi."""
MAX_ACTIVATION_ELEMENTS = 2**28
"""Every tensor the graph computes, together (1 GB of float32)."""
RUNTIME_BATCH = 2
"""The most frames the controller runtime encodes in one call (one per agent)."""
_SMALL_TENSOR = 1024
"""Initializers up to this many elements keep their values for shape inference (shapes and axes are small)."""
_ITEM_BYTES = {1: 4, 2: 1, 3: 1, 4: 2, 5: 2, 6: 4, 7: 8, 9: 1, 10: 2, 11: 8, 12: 4, 13: 8, 14: 8, 15: 16, 16: 2}
"""Bytes per element of each ONNX TensorProto data type (strings: counted as 1)."""


def check_graph(model: Any, file_bytes: int, where: str, *, image_size: tuple[int, int]) -> None:
    """Refuse (`ConfigError`, one line naming `where` and the node or tensor) an encoder graph the runtime must not
    build: see the module's docstring. `file_bytes` is the size of the serialised model."""
    import onnx

    if any(o.domain not in ("", "ai.onnx") for o in model.opset_import) or len(model.functions):
        raise ConfigError(f"{where}: array 'encoder_onnx' uses operators outside the ONNX standard domain")
    graph = model.graph
    if len(graph.sparse_initializer):
        raise ConfigError(f"{where}: array 'encoder_onnx' holds a sparse tensor (its dense size is not in the file)")
    declared = 0
    for node in graph.node:
        if node.domain not in ("", "ai.onnx") or node.op_type not in ALLOWED_OPS:
            raise ConfigError(
                f"{where}: array 'encoder_onnx' node {_name(node)!r} is a {node.op_type}, which an encoder may not "
                "use (only the operators gripkit's exporter writes: no control flow, no tensors sized by data)"
            )
        for attribute in node.attribute:
            if attribute.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS) or attribute.HasField(
                    "sparse_tensor"):
                raise ConfigError(f"{where}: array 'encoder_onnx' node {_name(node)!r} holds a subgraph or a sparse "
                                  "tensor (its dense size is not in the file)")
            if attribute.HasField("t"):
                declared += _tensor_bytes(attribute.t)
    declared += sum(_tensor_bytes(tensor) for tensor in graph.initializer)
    if declared > file_bytes:
        raise ConfigError(
            f"{where}: array 'encoder_onnx' declares {declared} bytes of weights and constants in a model of "
            f"{file_bytes} bytes (not built)"
        )
    _check_computed_sizes(model, where, image_size)


def _name(node: Any) -> str:
    return node.name or (node.output[0] if node.output else node.op_type)


def _tensor_bytes(tensor: Any) -> int:
    return math.prod(max(int(d), 0) for d in tensor.dims) * _ITEM_BYTES.get(tensor.data_type, 1)


def _check_computed_sizes(model: Any, where: str, image_size: tuple[int, int]) -> None:
    """Infer every computed tensor's shape from the input fixed at (`RUNTIME_BATCH`, 3, H, W), on a copy of the
    graph whose large initializers carry only their shapes (inference needs no weights, and a ResNet's would be
    copied twice over)."""
    from onnx import helper, shape_inference

    graph = model.graph
    initializers = {t.name for t in graph.initializer}
    image = next(i for i in graph.input if i.name not in initializers)
    fixed = helper.make_tensor_value_info(image.name, image.type.tensor_type.elem_type,
                                          [RUNTIME_BATCH, 3, *image_size])
    small = [t for t in graph.initializer if math.prod(t.dims) <= _SMALL_TENSOR]
    shapes_only = [helper.make_tensor_value_info(t.name, t.data_type, list(t.dims))
                   for t in graph.initializer if math.prod(t.dims) > _SMALL_TENSOR]
    skeleton = helper.make_graph(list(graph.node), graph.name, [fixed, *shapes_only], list(graph.output),
                                 initializer=small)
    copy = helper.make_model(skeleton, opset_imports=list(model.opset_import))
    copy.ir_version = model.ir_version
    try:
        inferred = shape_inference.infer_shapes(copy, check_type=True, strict_mode=True, data_prop=True)
    except Exception as exc:  # noqa: BLE001 - onnx raises several unrelated types for a graph that does not fit
        raise ConfigError(f"{where}: array 'encoder_onnx' has shapes that do not fit together "
                          f"({one_line(exc)[:200]})") from None
    known = {v.name: v for v in (*inferred.graph.output, *inferred.graph.value_info)}
    total = 0
    for node in inferred.graph.node:
        for name in node.output:
            size = _elements(known.get(name))
            if size is None:
                raise ConfigError(f"{where}: array 'encoder_onnx' tensor {name!r} has a size that cannot be told "
                                  f"from a {RUNTIME_BATCH}x3x{image_size[0]}x{image_size[1]} input (not built)")
            if size > MAX_TENSOR_ELEMENTS:
                raise ConfigError(f"{where}: array 'encoder_onnx' tensor {name!r} would hold {size} elements, more "
                                  f"than the {MAX_TENSOR_ELEMENTS} an encoder may compute (not built)")
            total += size
    if total > MAX_ACTIVATION_ELEMENTS:
        raise ConfigError(f"{where}: array 'encoder_onnx' computes {total} elements in all, more than the "
                          f"{MAX_ACTIVATION_ELEMENTS} an encoder may (not built)")


def _elements(value: Any) -> int | None:
    """The element count of an inferred value, None unless every dimension is a known number."""
    if value is None or not value.type.tensor_type.HasField("shape"):
        return None
    dims = value.type.tensor_type.shape.dim
    if not all(d.HasField("dim_value") and d.dim_value >= 0 for d in dims):
        return None
    return math.prod(d.dim_value for d in dims)
