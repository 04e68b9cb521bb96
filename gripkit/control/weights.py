"""The weights bundle: one `.npz` holding the MPC parameters, the encoder (ONNX) and a model card.

Read with `allow_pickle=False`; every array is checked (name, dtype, shape, finiteness, sign, the joint
cost's PSD condition, the encoder's output size) and a bad file is refused with a `ConfigError` naming the
file and the array. Arrays (M = embedding size, N = horizon):

| array | dtype | shape | meaning |
|---|---|---|---|
| kind | str | () | "single" or "two-agent" |
| dt, Q_v, Q_a, P, eps | float | () | control period (s) and cost constants, all > 0 |
| horizon | int | () | N ≥ 1 |
| A_f, L_q | float | (M,), (M, M) | tactile dynamics and cost factor (shared by the agents) |
| C_f, L_qc, alpha | float | (M,), (M, M), () | two-agent only: coupling; Q0 ± α·Qc ⪰ 0 |
| a_max, v_max, p_min, p_max | float | () | optional bounds (mm/s², mm/s, mm) |
| encoder_onnx | uint8 | (bytes,) | the encoder, an ONNX model: (B, 3, H, W) float32 → (B, M) |
| image_size | int | (2,) | (height, width) the encoder takes, 224×224 in the paper |
| norm_mean, norm_std | float | () or (3,) | input normalisation after scaling to 0..1 (paper: 0, 0.2) |
| model_card | str | () | JSON: agent_order, sensor_serials, image_size, normalisation, |
| | | | training_data_hash, created, notes |

`init_weights` builds a complete, valid bundle for tests and demos (see its docstring for what it is).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, UsageError, one_line
from .npz_guard import check_archive

KINDS = ("single", "two-agent")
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
KNOWN = (*REQUIRED, *TWO_AGENT_ONLY, *BOUNDS)
CARD_KEYS = ("agent_order", "sensor_serials", "image_size", "normalisation", "training_data_hash", "created", "notes")

MAX_HORIZON = 100
"""The runtime is sized for horizons up to this (10 s at 10 Hz; the paper uses 15): a longer one is refused."""
MAX_EMBEDDING_SIZE = 128
"""The runtime is sized for embeddings up to this (the paper uses 20): a larger M is refused."""
MAX_IMAGE_PX = 4096
"""Largest encoder image side accepted (the paper feeds 224×224)."""

PAPER_CONSTANTS = {"P": 5.0, "Q_v": 200.0, "Q_a": 1.0, "M": 20, "N": 15, "eps": 1e-4, "dt": 0.1}
"""Table I/II of the bi-manual paper (control at 10 Hz)."""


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
    source: str = field(default="weights bundle", compare=False)

    @property
    def agents(self) -> int:
        """1 for a single-agent bundle, 2 for a two-agent one."""
        return 2 if self.kind == "two-agent" else 1

    @property
    def embedding_size(self) -> int:
        """M, the length of one agent's tactile embedding."""
        return int(self.A_f.shape[0])


# --------------------------------------------------------------------------- loading
def load_weights(path: str | Path) -> WeightsBundle:
    """Read and check a weights file; refuse a bad one with a one-line `ConfigError` naming the array."""
    path = Path(path)
    where = f"weights file {path}"
    if path.is_dir():
        raise ConfigError(f"{where} is a folder, not a .npz file")
    if not path.is_file():
        raise ConfigError(f"{where} does not exist")
    check_archive(path, where)  # declared sizes first: numpy allocates whatever a header asks for
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(f"{where} is not a readable .npz archive ({exc})") from exc
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ConfigError(f"{where} is a single .npy array, not a .npz weights bundle")
    with archive:
        names = set(archive.files)
        unknown = sorted(names - set(KNOWN))
        if unknown:
            raise ConfigError(f"{where}: unknown array '{unknown[0]}' (known: {', '.join(KNOWN)})")
        for name in REQUIRED:
            if name not in names:
                raise ConfigError(f"{where}: required array '{name}' is missing")
        arrays = {name: _read_member(archive, name, where) for name in sorted(names)}
    bundle = _bundle_from_arrays(arrays, where)
    check_bundle(bundle, where)
    return bundle


def _read_member(archive: np.lib.npyio.NpzFile, name: str, where: str) -> np.ndarray:
    """One array of the archive; an object array (it needs pickle), a damaged member or one that is not a
    .npy array at all is refused naming it."""
    try:
        arr = archive[name]
    except ValueError as exc:
        if "pickle" in str(exc):  # numpy refuses object arrays when allow_pickle=False
            raise ConfigError(f"{where}: array '{name}' holds Python objects (pickle is refused)") from exc
        raise ConfigError(f"{where}: array '{name}' cannot be read ({one_line(exc)})") from exc
    except Exception as exc:  # noqa: BLE001 - zip, zlib and the .npy header parser raise unrelated types
        raise ConfigError(f"{where}: array '{name}' cannot be read ({one_line(exc)})") from exc
    if not isinstance(arr, np.ndarray):  # numpy hands back the raw bytes of a member that is not .npy
        raise ConfigError(f"{where}: member '{name}' is not a .npy array")
    return arr


def _bundle_from_arrays(a: dict[str, np.ndarray], where: str) -> WeightsBundle:
    """Check dtypes and shapes while converting the raw arrays to a bundle (values are checked after)."""

    def text(name: str) -> str:
        arr = a[name]
        if arr.dtype.kind != "U" or arr.shape != ():
            raise ConfigError(f"{where}: array '{name}' must be a string scalar, got {_describe(arr)}")
        return str(arr[()])

    def real(name: str, shape: tuple[int, ...]) -> np.ndarray:
        arr = a[name]
        if arr.dtype.kind not in "fiu":
            raise ConfigError(f"{where}: array '{name}' must hold real numbers, got {_describe(arr)}")
        if arr.shape != shape:
            raise ConfigError(f"{where}: array '{name}' has shape {arr.shape}, expected {shape}")
        return arr.astype(np.float64)

    def scalar(name: str) -> float:
        return float(real(name, ()))

    kind = text("kind")
    if kind not in KINDS:
        raise ConfigError(f"{where}: array 'kind' is {kind!r}, expected one of {', '.join(KINDS)}")
    A_f = a["A_f"]
    if A_f.ndim != 1 or A_f.shape[0] < 1:
        raise ConfigError(f"{where}: array 'A_f' has shape {A_f.shape}, expected (M,) with M >= 1")
    M = A_f.shape[0]
    if kind == "two-agent":
        for name in TWO_AGENT_ONLY:
            if name not in a:
                raise ConfigError(f"{where}: array '{name}' is required for kind 'two-agent' and is missing")
    else:
        for name in TWO_AGENT_ONLY:
            if name in a:
                raise ConfigError(f"{where}: array '{name}' belongs to two-agent weights but kind is 'single'")
    horizon = a["horizon"]
    if horizon.dtype.kind not in "iu" or horizon.shape != ():
        raise ConfigError(f"{where}: array 'horizon' must be an integer scalar, got {_describe(horizon)}")
    encoder = a["encoder_onnx"]
    if encoder.dtype != np.uint8 or encoder.ndim != 1:
        raise ConfigError(f"{where}: array 'encoder_onnx' must be 1-D uint8 bytes, got {_describe(encoder)}")
    image_size = a["image_size"]
    if image_size.dtype.kind not in "iu" or image_size.shape != (2,):
        raise ConfigError(
            f"{where}: array 'image_size' must be 2 integers (height, width), got {_describe(image_size)}"
        )
    norms = {}
    for name in ("norm_mean", "norm_std"):
        arr = a[name]
        if arr.dtype.kind not in "fiu" or arr.shape not in ((), (3,)):
            raise ConfigError(f"{where}: array '{name}' must be a real scalar or 3 values, got {_describe(arr)}")
        norms[name] = tuple(float(x) for x in np.atleast_1d(arr.astype(np.float64)))
    try:
        card = json.loads(text("model_card"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: array 'model_card' is not valid JSON ({exc.msg})") from exc
    two = kind == "two-agent"
    return WeightsBundle(
        kind=kind,
        dt=scalar("dt"),
        horizon=int(horizon),
        Q_v=scalar("Q_v"),
        Q_a=scalar("Q_a"),
        P=scalar("P"),
        eps=scalar("eps"),
        A_f=real("A_f", (M,)),
        L_q=real("L_q", (M, M)),
        C_f=real("C_f", (M,)) if two else None,
        L_qc=real("L_qc", (M, M)) if two else None,
        alpha=scalar("alpha") if two else None,
        **{name: (scalar(name) if name in a else None) for name in BOUNDS},
        encoder_onnx=encoder.tobytes(),
        image_size=(int(image_size[0]), int(image_size[1])),
        norm_mean=norms["norm_mean"],
        norm_std=norms["norm_std"],
        model_card=card,
        source=where,
    )


def _describe(arr: np.ndarray) -> str:
    return f"dtype {arr.dtype} shape {arr.shape}"


# --------------------------------------------------------------------------- checking
def check_bundle(b: WeightsBundle, where: str | None = None) -> None:
    """Check the values of a bundle: finite, positive constants, PSD joint cost, encoder size, model card."""
    where = where or b.source
    if b.kind not in KINDS:
        raise ConfigError(f"{where}: array 'kind' is {b.kind!r}, expected one of {', '.join(KINDS)}")
    M = b.embedding_size
    two = b.kind == "two-agent"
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
    frame to it, so a model made for another size would fail on the first frame.
    """
    import onnx

    try:
        model = onnx.load_model_from_string(onnx_bytes)
        external = next((t.name for t in _tensors(model.graph) if t.data_location == onnx.TensorProto.EXTERNAL), None)
        if external is None:
            onnx.checker.check_model(model)
    except Exception as exc:  # noqa: BLE001 - onnx raises several unrelated types for a bad model
        raise ConfigError(f"{where}: array 'encoder_onnx' is not a valid ONNX model ({one_line(exc)[:200]})") from exc
    if external is not None:  # onnxruntime would read it from a file in whatever folder gripkit runs in
        raise ConfigError(
            f"{where}: array 'encoder_onnx' keeps tensor '{external}' in an external data file; "
            f"the bundle must hold the whole model"
        )
    initializers = {init.name for init in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in initializers]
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
    return int(out_dims[1].dim_value)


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


# --------------------------------------------------------------------------- saving
def save_weights(path: str | Path, bundle: WeightsBundle) -> Path:
    """Check `bundle` and write it atomically as a weights file (refuses an invalid bundle, and a path that
    cannot be written with a one-line `UsageError` naming it)."""
    path = Path(path)
    check_bundle(bundle, f"weights bundle for {path}")
    if path.is_dir():
        raise UsageError(f"cannot write weights file {path}: it is a folder")
    if path.parent.exists() and not path.parent.is_dir():
        raise UsageError(f"cannot write weights file {path}: {path.parent} is not a folder")
    arrays: dict[str, np.ndarray] = {
        "kind": np.array(bundle.kind),
        "horizon": np.array(bundle.horizon, dtype=np.int64),
        **{name: np.array(getattr(bundle, name), dtype=np.float64) for name in SCALARS},
        "A_f": np.asarray(bundle.A_f, dtype=np.float64),
        "L_q": np.asarray(bundle.L_q, dtype=np.float64),
        "encoder_onnx": np.frombuffer(bundle.encoder_onnx, dtype=np.uint8),
        "image_size": np.array(bundle.image_size, dtype=np.int64),
        "norm_mean": _norm_array(bundle.norm_mean),
        "norm_std": _norm_array(bundle.norm_std),
        "model_card": np.array(json.dumps(bundle.model_card, sort_keys=True)),
    }
    if bundle.kind == "two-agent":
        arrays["C_f"] = np.asarray(bundle.C_f, dtype=np.float64)
        arrays["L_qc"] = np.asarray(bundle.L_qc, dtype=np.float64)
        arrays["alpha"] = np.array(bundle.alpha, dtype=np.float64)
    for name in BOUNDS:
        if getattr(bundle, name) is not None:
            arrays[name] = np.array(getattr(bundle, name), dtype=np.float64)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)
        os.replace(tmp, path)
    except OSError as exc:
        raise UsageError(f"cannot write weights file {path}: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    return path


def _norm_array(values: tuple[float, ...]) -> np.ndarray:
    return np.array(values[0] if len(values) == 1 else values, dtype=np.float64)


# --------------------------------------------------------------------------- initial bundle
DEMO_CONTACT_TARGET = 0.8
"""Contact level the demo controller holds: chroma deviation (percent) of a firm contact, see `init_weights`."""
DEMO_CONTACT_PER_MM = 0.5
"""The demo model's belief of how much the contact level rises per mm of closing once touching."""
DEMO_CONTACT_WEIGHT = 30000.0
"""L_q[0, 0]: weight of the contact error against Q_v = 200 on velocity (sets the approach speed)."""
DEMO_BOUNDS = {"a_max": 100.0, "v_max": 20.0}
"""mm/s² and mm/s; the openings are bounded at run time by the rig's stroke and safe minimum."""


def init_weights(
    kind: str, *, seed: int = 0, contact_target: float = DEMO_CONTACT_TARGET
) -> WeightsBundle:
    """A complete, valid bundle with the paper's constants and a hand-built demo encoder — NOT trained.

    MPC: P 5, Q_v 200, Q_a 1, M 20, N 15, eps 1e-4, dt 0.1 s, bounds `DEMO_BOUNDS` (no opening bounds:
    those come from the rig).
    Encoder (see `gripkit.control.encoder.demo_encoder_onnx`): embedding component 1 is a contact level —
    the spatial spread of the image's chromaticity after a 32-px pooling that averages the markers away
    (0 on a uniform gel, rising with the coloured rims a pressed object makes) — minus `contact_target`.
    Components 2..M are seeded random projections of a coarse 5×5 colour map, carried for shape only.
    Dynamics: A_f[0] = −DEMO_CONTACT_PER_MM·dt (closing, v < 0, raises the contact level), all other
    A_f entries 0; L_q = diag(√DEMO_CONTACT_WEIGHT, 0, …): the cost sees only component 1, so the
    MPC closes until the contact level reaches the target and then holds (f₁ = 0, v = 0 is its rest
    point; a plan from there is the current opening). Two agents: C_f = 0.1·A_f (closing one gripper
    presses the object a little into the other), L_qc = L_q, α = 0.1 (Q0 ± α·Qc ⪰ 0 holds).
    Before touching, the model's belief that closing helps is wrong (nothing changes), so it keeps
    closing at a speed proportional to how far below target it is (≈ 3.4 mm/s on the simulated gel,
    ≈ 5.5 mm/s per unit of contact error); that is the intended demo behaviour.
    On the simulated rig it settles and holds 0.3–1 mm past first touch on rigid and medium objects
    (wood, hard rubber, PVC pipe, Pringles can, pepperoni stick); it squeezes soft objects that barely
    mark the gel much further (gel block ≈ 6 mm, foam: until the rig's safe minimum). Stable while the
    true contact level rises by less than ≈ 5 per mm (the model assumes 0.5).
    """
    from .encoder import demo_encoder_onnx

    if kind not in KINDS:
        raise ConfigError(f"init_weights: kind {kind!r} is not one of {', '.join(KINDS)}")
    if seed < 0:
        raise UsageError(f"init_weights: seed must be >= 0, got {seed}")
    c = PAPER_CONSTANTS
    M, dt = int(c["M"]), float(c["dt"])
    A_f = np.zeros(M)
    A_f[0] = -DEMO_CONTACT_PER_MM * dt
    L_q = np.zeros((M, M))
    L_q[0, 0] = math.sqrt(DEMO_CONTACT_WEIGHT)
    two = kind == "two-agent"
    agents = ["agent 1", "agent 2"] if two else ["agent 1"]
    card = {
        "agent_order": agents,
        "sensor_serials": [],
        "image_size": [224, 224],
        "normalisation": {"mean": [0.0], "std": [0.2]},
        "training_data_hash": "none (untrained demo bundle)",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "notes": (
            f"gripkit init_weights(kind={kind!r}, seed={seed}, contact_target={contact_target:g}): a demo "
            "controller, not a trained one. Embedding 1 = chroma-spread contact level minus target; the MPC "
            "closes until the target is reached, then holds."
        ),
    }
    return WeightsBundle(
        kind=kind,
        dt=dt,
        horizon=int(c["N"]),
        Q_v=float(c["Q_v"]),
        Q_a=float(c["Q_a"]),
        P=float(c["P"]),
        eps=float(c["eps"]),
        A_f=A_f,
        L_q=L_q,
        C_f=0.1 * A_f if two else None,
        L_qc=L_q.copy() if two else None,
        alpha=0.1 if two else None,
        **DEMO_BOUNDS,
        encoder_onnx=demo_encoder_onnx(M, seed=seed, contact_target=contact_target),
        image_size=(224, 224),
        norm_mean=(0.0,),
        norm_std=(0.2,),
        model_card=card,
        source=f"init_weights({kind})",
    )
