"""Reading a label file that holds a pickle (LeTac-MPC's per-material `.npy` dicts) without running its code.

A pickle is a program: loading one calls whatever it names (os.system included). `np.load(allow_pickle=True)`
would run it. This reader resolves only the numpy constructors a saved dict of numbers needs (a 0-d object
array, dtypes, scalars), refuses every other name before anything is called, and accepts the result only
if it is a dict of trial numbers to openings.
"""

from __future__ import annotations

import io
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.errors import DataError
from gripkit.files.safe_read import FileKind, read_bytes

MAX_LABEL_FILE_BYTES = 1 << 20
"""A dict of a few hundred labels is a few kB; a bigger file is not a label file."""
_NPY_LABELS = FileKind("a label file", MAX_LABEL_FILE_BYTES, DataError)


def _numpy_multiarray() -> Any:
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray  # type: ignore[no-redef]
    return multiarray


def _allowed() -> dict[tuple[str, str], Any]:
    """The names a numpy-saved dict of numbers refers to (under numpy 1's and numpy 2's module names)."""
    multiarray = _numpy_multiarray()
    import _codecs  # protocol-2 pickles spell bytes as _codecs.encode(text, "latin1"): a pure function

    allowed: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
                                           ("_codecs", "encode"): _codecs.encode}
    for module in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(module, "_reconstruct")] = multiarray._reconstruct
        allowed[(module, "scalar")] = multiarray.scalar
    return allowed


class _Refused(pickle.UnpicklingError):
    """The pickle names something this reader does not resolve."""


class _NumbersOnly(pickle.Unpickler):
    """An unpickler that resolves nothing but `_allowed()` and never imports a module."""

    def __init__(self, data: bytes) -> None:
        super().__init__(io.BytesIO(data))
        self._allowed = _allowed()

    def find_class(self, module: str, name: str) -> Any:
        found = self._allowed.get((module, name))
        if found is None:
            raise _Refused(f"it would call {module}.{name}")
        return found

    def persistent_load(self, pid: Any) -> Any:
        raise _Refused("it refers to an external object")


def read_npy_labels(path: Path) -> dict[int, float | None]:
    """The {trial: opening mm or None} dict a LeTac-MPC `.npy` file holds; anything else is a `DataError`."""
    path = Path(path)
    try:
        handle = io.BytesIO(read_bytes(path, _NPY_LABELS))  # bounded: a FIFO or /dev/zero is refused unread
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
        body = handle.read()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:  # numpy's own message for a file that is not .npy
        raise DataError(f"{path}: not a .npy file ({exc})") from None
    if dtype != np.dtype(object) or shape != ():
        raise DataError(f"{path}: holds a {dtype} array of shape {shape}, not a dict of trial labels")
    return loads_labels(body, str(path))


def loads_labels(data: bytes, where: str) -> dict[int, float | None]:
    """Unpickle `data` with only numpy's number constructors and check it is {trial: mm or None}."""
    try:
        value = _NumbersOnly(data).load()
    except _Refused as exc:
        raise DataError(f"{where}: pickle refused: {exc} (only a dict of trial numbers to openings is read)") from None
    except Exception as exc:  # noqa: BLE001 - a truncated or garbled pickle can raise almost anything
        raise DataError(f"{where}: not a readable pickle ({type(exc).__name__}: {exc})") from None
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype == object:
        value = value.item()
    if not isinstance(value, dict):
        raise DataError(f"{where}: holds a {type(value).__name__}, not a dict of trial labels")
    return {_trial_key(key, where): _opening(key, item, where) for key, item in value.items()}


def _trial_key(key: Any, where: str) -> int:
    if isinstance(key, bool) or not isinstance(key, int | str | np.integer):
        raise DataError(f"{where}: key {key!r} is not a trial number")
    if isinstance(key, str) and not key.strip().isdigit():
        raise DataError(f"{where}: key {key!r} is not a trial number")
    return int(key)


def _opening(key: Any, value: Any, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise DataError(f"{where}: trial {key!r}: {type(value).__name__} {value!r} is not an opening in mm")
    number = float(value)
    if not math.isfinite(number):
        raise DataError(f"{where}: trial {key!r}: {number} is not an opening in mm")
    return number
