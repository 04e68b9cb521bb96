"""The value checks of a weights bundle: finite and positive constants, a PSD joint cost, a self-contained ONNX
encoder whose output size is the MPC's M, and a model card that agrees with the arrays.

Both loading and saving run `check_bundle`, so no bundle the runtime cannot use is read or written.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from gripkit.control.bundle.contents import (
    BOUNDS,
    CARD_KEYS,
    KINDS,
    MAX_EMBEDDING_SIZE,
    MAX_HORIZON,
    MAX_IMAGE_PX,
    SCALARS,
    TWO_AGENT_ONLY,
    WeightsBundle,
)
from gripkit.control.bundle.graph import check_graph
from gripkit.control.defaults import ControllerKind
from gripkit.errors import ConfigError, one_line


def check_bundle(b: WeightsBundle, where: str | None = None) -> None:
    """Check the values of a bundle: finite, positive constants, PSD joint cost, encoder size, model card."""
    where = where or b.source
    if b.kind not in KINDS:
        raise ConfigError(f"{where}: array 'kind' is {b.kind!r}, expected one of {', '.join(KINDS)}")
    M = b.embedding_size
    two = b.kind == ControllerKind.TWO_AGENT
    matrices = {"A_f": (b.A_f, (M,)), "L_q": (b.L_q, (M, M))}
    if two:
        if b.C_f is None or b.L_qc is None or b.alpha is None:
            missing = next(n for n in TWO_AGENT_ONLY if getattr(b, n) is None)
            raise ConfigError(f"{where}: array '{missing}' is required for kind 'two-agent' and is missing")
        matrices.update({"C_f": (b.C_f, (M,)), "L_qc": (b.L_qc, (M, M))})
    else:
        present = [n for n in TWO_AGENT_ONLY if getattr(b, n) is not None]
        if present:
            raise ConfigError(f"{where}: array '{present[0]}' belongs to two-agent weights but kind is 'single'")
    for name, (arr, shape) in matrices.items():
        if arr.shape != shape:
            raise ConfigError(f"{where}: array '{name}' has shape {arr.shape}, expected {shape}")
        if not np.isfinite(arr).all():
            raise ConfigError(f"{where}: array '{name}' contains NaN or inf")
    scalars = {n: getattr(b, n) for n in (*SCALARS, "horizon", "alpha", *BOUNDS) if getattr(b, n) is not None}
    for name, value in scalars.items():
        if not math.isfinite(value):
            raise ConfigError(f"{where}: array '{name}' is {value}, expected a finite number")
    for name in (*SCALARS, "horizon", "a_max", "v_max"):
        value = scalars.get(name)
        if value is not None and value <= 0:
            raise ConfigError(f"{where}: array '{name}' is {value:g}, expected > 0")
    if b.horizon > MAX_HORIZON:
        raise ConfigError(f"{where}: array 'horizon' is {b.horizon}, expected at most {MAX_HORIZON}")
    if M > MAX_EMBEDDING_SIZE:
        raise ConfigError(f"{where}: array 'A_f' has M={M} entries, expected at most {MAX_EMBEDDING_SIZE}")
    if b.p_min is not None and b.p_min < 0:
        raise ConfigError(f"{where}: array 'p_min' is {b.p_min:g} mm, expected >= 0")
    if b.p_min is not None and b.p_max is not None and not b.p_min < b.p_max:
        raise ConfigError(f"{where}: arrays 'p_min' {b.p_min:g} and 'p_max' {b.p_max:g} leave no opening")
    if two:
        _check_joint_cost_psd(b, where)
    if len(b.image_size) != 2 or min(b.image_size) < 1 or max(b.image_size) > MAX_IMAGE_PX:
        raise ConfigError(f"{where}: array 'image_size' is {b.image_size}, expected two sizes 1..{MAX_IMAGE_PX}")
    for name in ("norm_mean", "norm_std"):
        values = getattr(b, name)
        if len(values) not in (1, 3) or not all(math.isfinite(x) for x in values):
            raise ConfigError(f"{where}: array '{name}' is {values}, expected 1 or 3 finite values")
    if min(b.norm_std) <= 0:
        raise ConfigError(f"{where}: array 'norm_std' is {b.norm_std}, expected > 0")
    _check_model_card(b, where)
    size = encoder_output_size(b.encoder_onnx, where, image_size=b.image_size)
    if size != M:
        raise ConfigError(
            f"{where}: array 'encoder_onnx' outputs embeddings of size {size} but the MPC's A_f has M={M}"
        )


def _check_joint_cost_psd(b: WeightsBundle, where: str) -> None:
    """Q is PSD iff Q0 + αQc ⪰ 0 and Q0 − αQc ⪰ 0 (blocks: the embedding part and Q_v·(1 ± α))."""
    M = b.embedding_size
    with np.errstate(all="ignore"):
        W0 = b.L_q @ b.L_q.T + b.eps * np.eye(M)
        Wc = b.L_qc @ b.L_qc.T + b.eps * np.eye(M)
        joints = {sign: W0 + sign * b.alpha * Wc for sign in (1.0, -1.0)}
    if not all(np.isfinite(m).all() for m in (W0, *joints.values())):
        raise ConfigError(f"{where}: arrays 'L_q', 'L_qc', 'alpha' are so large that the joint cost overflows")
    for sign, joint in joints.items():
        lowest = float(np.linalg.eigvalsh(joint).min())
        scale = max(1.0, float(np.abs(W0).max()), abs(b.alpha) * float(np.abs(Wc).max()))
        if lowest < -1e-9 * scale or 1.0 + sign * b.alpha < 0:
            worst = min(lowest, b.Q_v * (1.0 + sign * b.alpha))
            op = "+" if sign > 0 else "−"
            raise ConfigError(
                f"{where}: array 'alpha' ({b.alpha:g}) with 'L_qc' makes the joint cost indefinite: "
                f"Q0 {op} α·Qc has eigenvalue {worst:.3g} < 0"
            )


def _check_model_card(b: WeightsBundle, where: str) -> None:
    card = b.model_card
    if not isinstance(card, dict):
        raise ConfigError(f"{where}: array 'model_card' must be a JSON object")
    for key in CARD_KEYS:
        if key not in card:
            raise ConfigError(f"{where}: array 'model_card' lacks '{key}'")
    order = card["agent_order"]
    if not (isinstance(order, list) and len(order) == b.agents and all(isinstance(x, str) and x for x in order)):
        raise ConfigError(
            f"{where}: array 'model_card' agent_order must name {b.agents} agent(s), got {order!r}"
        )
    serials = card["sensor_serials"]
    if not (
        isinstance(serials, list)
        and len(serials) in (0, b.agents)
        and all(isinstance(s, str) and s for s in serials)
        and len(set(serials)) == len(serials)
    ):
        raise ConfigError(
            f"{where}: array 'model_card' sensor_serials must be empty or list {b.agents} distinct serial(s), "
            f"got {serials!r}"
        )
    if not isinstance(card["image_size"], list) or card["image_size"] != list(b.image_size):
        raise ConfigError(
            f"{where}: array 'model_card' image_size {card['image_size']} disagrees with 'image_size' "
            f"{list(b.image_size)}"
        )
    norm = card["normalisation"]
    expected = {"mean": list(b.norm_mean), "std": list(b.norm_std)}
    if not isinstance(norm, dict) or {k: _as_list(norm.get(k)) for k in expected} != expected:
        raise ConfigError(
            f"{where}: array 'model_card' normalisation {norm} disagrees with 'norm_mean'/'norm_std' {expected}"
        )


def _as_list(value: Any) -> Any:
    """A card's number or list of numbers as a list (anything else as is, so that it compares unequal)."""
    return [value] if isinstance(value, int | float) and not isinstance(value, bool) else value


def encoder_output_size(onnx_bytes: bytes, where: str, *, image_size: tuple[int, int] | None = None) -> int:
    """The embedding size M an ONNX encoder declares: input (B, 3, H, W) float32, output (B, M) with M fixed.

    With `image_size`, a fixed H or W of the model must be that (height, width): the runtime resizes every
    frame to it, so a model made for another size would fail on the first frame. The graph itself must be one
    the runtime may build (`graph.check_graph`: operators, tensor data, computed sizes).
    """
    model = parse_encoder(onnx_bytes, where)
    _check_io(model, where, image_size)
    check_graph(model, len(onnx_bytes), where, image_size=image_size or _fixed_size(model))
    return int(model.graph.output[0].type.tensor_type.shape.dim[1].dim_value)


def parse_encoder(onnx_bytes: bytes, where: str) -> Any:
    """The ONNX model in `onnx_bytes`, whole (no external data) and passing onnx's own checker; `ConfigError`
    naming `where` otherwise."""
    import onnx

    try:
        model = onnx.load_model_from_string(onnx_bytes)
        external = next((t.name for t in _tensors(model.graph) if t.data_location == onnx.TensorProto.EXTERNAL), None)
        if external is None:
            onnx.checker.check_model(model)
    except Exception as exc:
        raise ConfigError(f"{where}: array 'encoder_onnx' is not a valid ONNX model ({one_line(exc)[:200]})") from exc
    if external is not None:  # onnxruntime would read it from a file in whatever folder gripkit runs in
        raise ConfigError(
            f"{where}: array 'encoder_onnx' keeps tensor '{external}' in an external data file; "
            f"the bundle must hold the whole model"
        )
    return model


def _fixed_size(model: Any) -> tuple[int, int]:
    """The (H, W) an encoder's input fixes, where no bundle says the image size (224×224 where it leaves them free)."""
    dims = next(iter(_image_inputs(model))).type.tensor_type.shape.dim[2:]
    return tuple(d.dim_value if d.HasField("dim_value") else 224 for d in dims)  # type: ignore[return-value]


def _image_inputs(model: Any) -> list[Any]:
    initializers = {init.name for init in model.graph.initializer}
    return [i for i in model.graph.input if i.name not in initializers]


def _check_io(model: Any, where: str, image_size: tuple[int, int] | None) -> None:
    """One float32 (B, 3, H, W) input (H, W as `image_size` where the model fixes them), one (B, M) output."""
    import onnx

    inputs = _image_inputs(model)
    if len(inputs) != 1 or len(model.graph.output) != 1:
        raise ConfigError(f"{where}: array 'encoder_onnx' must have one image input and one embedding output")
    in_type = inputs[0].type.tensor_type
    if in_type.elem_type != onnx.TensorProto.FLOAT:
        name = onnx.TensorProto.DataType.Name(in_type.elem_type)
        raise ConfigError(f"{where}: array 'encoder_onnx' input must be float32 images, the model takes {name}")
    in_dims = in_type.shape.dim
    if len(in_dims) != 4 or (in_dims[1].HasField("dim_value") and in_dims[1].dim_value != 3):
        raise ConfigError(f"{where}: array 'encoder_onnx' input must be (B, 3, H, W)")
    if image_size is not None:
        fixed = [d.dim_value if d.HasField("dim_value") else None for d in in_dims[2:]]
        if any(f is not None and f != want for f, want in zip(fixed, image_size, strict=True)):
            raise ConfigError(
                f"{where}: array 'encoder_onnx' takes images of {fixed[0] or 'any'}x{fixed[1] or 'any'} px "
                f"but 'image_size' is {image_size[0]}x{image_size[1]}"
            )
    out_dims = model.graph.output[0].type.tensor_type.shape.dim
    if len(out_dims) != 2 or not out_dims[1].HasField("dim_value"):
        raise ConfigError(f"{where}: array 'encoder_onnx' output must be (B, M) with a fixed M")


def _tensors(graph: Any) -> Iterator[Any]:
    """Every tensor an ONNX graph holds: initializers and tensor attributes, subgraphs included."""
    yield from graph.initializer
    for node in graph.node:
        for attribute in node.attribute:
            if attribute.HasField("t"):
                yield attribute.t
            yield from attribute.tensors
            for subgraph in (*([attribute.g] if attribute.HasField("g") else []), *attribute.graphs):
                yield from _tensors(subgraph)


def check_agent_order(bundle: WeightsBundle, sensor_serials: Sequence[str]) -> str | None:
    """Two-agent weights against the rig's sensors (agent order): the sensors differ and training fixes which one
    is agent 1, so a rig with the weights' two sensors the other way round is refused; for one with other sensors
    altogether the warning to give is returned (None: nothing to say)."""
    trained = [str(s) for s in bundle.model_card.get("sensor_serials") or []]
    present = list(sensor_serials)
    if bundle.kind != ControllerKind.TWO_AGENT or len(trained) != 2 or trained == present:
        return None
    if sorted(trained) == sorted(present):
        raise ConfigError(
            f"{bundle.source}: trained with agent 1 = sensor {trained[0]} and agent 2 = {trained[1]}, but the rig "
            f"has agent 1 = {present[0]}: swap agent1 and agent2 in the rig file"
        )
    return (f"{bundle.source} was trained with sensors {', '.join(trained)}; this rig has {', '.join(present)} "
            "(sensors differ: expect a different tactile appearance)")
