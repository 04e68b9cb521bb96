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
| encoder_input | str | () | optional: "difference" when the encoder takes the frame minus the sensor's |
| | | | no-contact reference; absent (= "frame") otherwise |

The bundle in memory and these names are `contents.py`'s, the value checks `checks.py`'s, and the
untrained demo bundle `demo_weights.init_weights`.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from gripkit.control.bundle.checks import check_bundle
from gripkit.control.bundle.contents import BOUNDS, KINDS, KNOWN, REQUIRED, SCALARS, TWO_AGENT_ONLY, WeightsBundle
from gripkit.control.bundle.npz_guard import check_archive
from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder_input import EncoderInput
from gripkit.errors import ConfigError, UsageError, one_line
from gripkit.files.atomic import atomic_path, write_failed


def load_weights(path: str | Path) -> WeightsBundle:
    """Read and check a weights file; refuse a bad one with a one-line `ConfigError` naming the array."""
    path = Path(path)
    where = f"weights file {path}"
    if path.is_dir():
        raise ConfigError(f"{where} is a folder, not a .npz file")
    if not path.exists():
        raise ConfigError(f"{where} does not exist")
    if not path.is_file():  # /dev/zero, a FIFO: reading would never end, or block
        raise ConfigError(f"{where} is not a regular file (a device, FIFO or socket), not a .npz file")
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
    except Exception as exc:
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
    if kind == ControllerKind.TWO_AGENT:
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
    encoder_input = text("encoder_input") if "encoder_input" in a else EncoderInput.FRAME.value
    if encoder_input not in {e.value for e in EncoderInput}:
        raise ConfigError(f"{where}: array 'encoder_input' is {encoder_input!r}, expected frame or difference")
    two = kind == ControllerKind.TWO_AGENT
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
        encoder_input=encoder_input,
        source=where,
    )


def _describe(arr: np.ndarray) -> str:
    return f"dtype {arr.dtype} shape {arr.shape}"


# --------------------------------------------------------------------------- saving
def save_weights(path: str | Path, bundle: WeightsBundle) -> Path:
    """Check `bundle` and write it atomically as a weights file (refuses an invalid bundle, and a path that
    cannot be written with a one-line `UsageError` naming it)."""
    path = Path(path)
    check_bundle(bundle, f"weights bundle for {path}")
    if bundle.encoder_input not in {e.value for e in EncoderInput}:
        raise UsageError(
            f"weights bundle for {path}: encoder_input {bundle.encoder_input!r} is not frame or difference"
        )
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
    if bundle.kind == ControllerKind.TWO_AGENT:
        arrays["C_f"] = np.asarray(bundle.C_f, dtype=np.float64)
        arrays["L_qc"] = np.asarray(bundle.L_qc, dtype=np.float64)
        arrays["alpha"] = np.array(bundle.alpha, dtype=np.float64)
    for name in BOUNDS:
        if getattr(bundle, name) is not None:
            arrays[name] = np.array(getattr(bundle, name), dtype=np.float64)
    if bundle.encoder_input != EncoderInput.FRAME.value:
        arrays["encoder_input"] = np.array(bundle.encoder_input)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_failed(path, exc, UsageError) from None
    with atomic_path(path, overwrite=True, error=UsageError) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
    return path


def _norm_array(values: tuple[float, ...]) -> np.ndarray:
    return np.array(values[0] if len(values) == 1 else values, dtype=np.float64)
