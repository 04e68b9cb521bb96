"""Crafted ONNX encoders that pass every check of their inputs and outputs ((B, 3, 224, 224) float32 → (B, 20))
but would make onnxruntime allocate gigabytes or run for ever: the attack of issue 19 on the weights."""

from __future__ import annotations

import numpy as np
from onnx import TensorProto, helper, numpy_helper

M = 20


def _encoder(nodes: list, initializers: list, extra: str | None) -> bytes:
    """image → global average → (B, 3) @ w (3, M) → embedding, plus `extra` (a scalar) added to it when given."""
    body = [
        helper.make_node("GlobalAveragePool", ["image"], ["pooled"]),
        helper.make_node("Flatten", ["pooled"], ["flat"], axis=1),
        helper.make_node("MatMul", ["flat", "w"], ["plain" if extra else "embedding"]),
        *nodes,
    ]
    if extra:
        body.append(helper.make_node("Add", ["plain", extra], ["embedding"]))
    graph = helper.make_graph(
        body, "hostile",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, 224, 224])],
        [helper.make_tensor_value_info("embedding", TensorProto.FLOAT, ["batch", M])],
        initializer=[numpy_helper.from_array(np.zeros((3, M), np.float32), "w"), *initializers],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model.SerializeToString()


def loop(trips: int = 10**12) -> bytes:
    """A Loop of `trips` iterations (each adds one to a counter)."""
    one = numpy_helper.from_array(np.array(1.0, np.float32), "one")
    body = helper.make_graph(
        [helper.make_node("Identity", ["cond_in"], ["cond_out"]),
         helper.make_node("Add", ["v_in", "one"], ["v_out"])],
        "body",
        [helper.make_tensor_value_info("i", TensorProto.INT64, []),
         helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
         helper.make_tensor_value_info("v_in", TensorProto.FLOAT, [])],
        [helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
         helper.make_tensor_value_info("v_out", TensorProto.FLOAT, [])],
    )
    inits = [numpy_helper.from_array(np.array(trips, np.int64), "trips"),
             numpy_helper.from_array(np.array(True), "cond"),
             numpy_helper.from_array(np.array(0.0, np.float32), "v0"), one]
    return _encoder([helper.make_node("Loop", ["trips", "cond", "v0"], ["count"], body=body)], inits, "count")


def constant_of_shape(side: int = 25000) -> bytes:
    """A side × side float tensor made from a two-number shape (2.5 GB at 25000)."""
    shape = numpy_helper.from_array(np.array([side, side], np.int64), "shape")
    nodes = [helper.make_node("ConstantOfShape", ["shape"], ["big"]),
             helper.make_node("ReduceMean", ["big"], ["mean"], keepdims=0)]
    return _encoder(nodes, [shape], "mean")


def padded_conv(pad: int = 12400) -> bytes:
    """Only allowed operators: a 1×1 convolution whose padding makes its output 25024² per channel."""
    w = numpy_helper.from_array(np.zeros((1, 3, 1, 1), np.float32), "cw")
    nodes = [helper.make_node("Conv", ["image", "cw"], ["wide"], pads=[pad] * 4),
             helper.make_node("ReduceMean", ["wide"], ["mean"], keepdims=0)]
    return _encoder(nodes, [w], "mean")


def sparse_constant(side: int = 25000) -> bytes:
    """A Constant whose sparse value is one number in a side × side dense tensor."""
    values = numpy_helper.from_array(np.array([1.0], np.float32), "values")
    indices = numpy_helper.from_array(np.array([0], np.int64), "indices")
    sparse = helper.make_sparse_tensor(values, indices, [side, side])
    nodes = [helper.make_node("Constant", [], ["dense"], sparse_value=sparse),
             helper.make_node("ReduceMean", ["dense"], ["mean"], keepdims=0)]
    return _encoder(nodes, [], "mean")


def hollow_initializer(side: int = 25000) -> bytes:
    """An initializer declaring side × side floats with no data behind them."""
    hollow = TensorProto(name="hollow", data_type=TensorProto.FLOAT, dims=[side, side])
    nodes = [helper.make_node("ReduceMean", ["hollow"], ["mean"], keepdims=0)]
    return _encoder(nodes, [hollow], "mean")


HOSTILE = {"loop": loop, "constant_of_shape": constant_of_shape, "padded_conv": padded_conv,
           "sparse_constant": sparse_constant, "hollow_initializer": hollow_initializer}


def thin_initializer(side: int = 25000) -> bytes:
    """An initializer declaring side × side floats over four bytes of data."""
    thin = TensorProto(name="thin", data_type=TensorProto.FLOAT, dims=[side, side], raw_data=bytes(4))
    nodes = [helper.make_node("ReduceMean", ["thin"], ["mean"], keepdims=0)]
    return _encoder(nodes, [thin], "mean")


def thin_constant(side: int = 25000) -> bytes:
    """A Constant node whose value declares side × side floats over four bytes of data."""
    thin = TensorProto(name="v", data_type=TensorProto.FLOAT, dims=[side, side], raw_data=bytes(4))
    nodes = [helper.make_node("Constant", [], ["dense"], value=thin),
             helper.make_node("ReduceMean", ["dense"], ["mean"], keepdims=0)]
    return _encoder(nodes, [], "mean")


HOSTILE.update(thin_initializer=thin_initializer, thin_constant=thin_constant)
