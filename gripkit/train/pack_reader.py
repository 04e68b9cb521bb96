"""Reading an `.h5` pack for training, as a hostile file: every group, attribute and array is looked for,
typed and sized before it is used, and what a pack declares is held to what it can hold.

A pack is HDF5, so a 20 KB file can declare a 40 GiB image stack that h5py would allocate on read. Each
array's declared size is therefore compared with the bytes it occupies in the file (deflate, gripkit's
only filter, inflates at most ~1032:1; an uncompressed array must be stored whole) and with hard caps
(frame size, frames per sub-trial) before a byte is read. Whatever is missing, mistyped or oversized is
one `DataError` naming the pack and the path inside it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset.pack import PACK_FORMAT  # noqa: F401 - read with the pack's other names from here
from gripkit.dataset.png_check import MAX_HEIGHT, MAX_WIDTH
from gripkit.errors import DataError

MAX_FRAMES = 100_000
"""Frames of one sub-trial (a protocol records tens; a LeTac folder ten)."""
MAX_INFLATION = 1100
"""Declared bytes per stored byte that deflate can reach (its bound is 1032:1): more is a lie."""
MAX_JSON_CHARS = 4_000_000
JSON_DEPTH = 64


class PackFile:
    """An open pack and the checked reads of its parts; `path` names it in every error."""

    def __init__(self, h5: Any, path: Path) -> None:
        self.h5 = h5
        self.path = path

    def fail(self, where: str, what: str) -> DataError:
        return DataError(f"{self.path}: {where}: {what} (a damaged or foreign pack: pack the dataset again)")

    def group(self, parent: Any, name: str, where: str) -> Any:
        import h5py

        item = parent.get(name) if isinstance(parent, h5py.Group) else None
        if not isinstance(item, h5py.Group):
            raise self.fail(f"{where}/{name}".lstrip("/"), "missing group" if item is None else "not a group")
        return item

    def attr(self, node: Any, name: str, kinds: tuple[type, ...], where: str) -> Any:
        if name not in node.attrs:
            raise self.fail(where, f"attribute {name!r} is missing")
        value = node.attrs[name]
        if isinstance(value, bytes):
            value = value.decode("utf-8", "replace")
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, kinds) or isinstance(value, bool) and bool not in kinds:
            raise self.fail(where, f"attribute {name!r} is {type(value).__name__}, not {kinds[0].__name__}")
        return value

    def json_attr(self, node: Any, name: str, where: str) -> Any:
        text = self.attr(node, name, (str,), where)
        if len(text) > MAX_JSON_CHARS:
            raise self.fail(where, f"attribute {name!r} is {len(text)} characters of JSON")
        try:
            value = json.loads(text)
        except RecursionError:
            raise self.fail(where, f"attribute {name!r} is JSON nested too deep") from None
        except (json.JSONDecodeError, ValueError) as exc:
            raise self.fail(where, f"attribute {name!r} is not JSON ({exc})") from None
        if _depth(value) > JSON_DEPTH:
            raise self.fail(where, f"attribute {name!r} is JSON nested too deep")
        return value

    def array(self, group: Any, name: str, where: str, *, kind: str, shape: tuple[int | None, ...]) -> np.ndarray:
        """The array `name` of `group` after its dtype kind (numpy's letters), its shape (None: any length) and
        its declared size against its storage are checked."""
        dataset = self.dataset(group, name, where, kind=kind, shape=shape)
        try:
            return np.asarray(dataset)
        except (OSError, ValueError, TypeError) as exc:
            raise self.fail(f"{where}/{name}", f"cannot be read ({' '.join(str(exc).split())})") from None

    def dataset(self, group: Any, name: str, where: str, *, kind: str, shape: tuple[int | None, ...]) -> Any:
        import h5py

        item = group.get(name)
        at = f"{where}/{name}"
        if not isinstance(item, h5py.Dataset):
            raise self.fail(at, "missing array" if item is None else "not an array")
        if item.dtype.kind not in kind:
            raise self.fail(at, f"dtype {item.dtype}, expected kind {kind!r}")
        if len(item.shape) != len(shape) or any(
            w is not None and w != d for w, d in zip(shape, item.shape, strict=True)
        ):
            wanted = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")"
            raise self.fail(at, f"shape {item.shape}, expected {wanted}")
        declared = int(np.prod(item.shape, dtype=np.int64)) * item.dtype.itemsize
        stored = int(item.id.get_storage_size())
        compressed = item.compression is not None
        if item.compression not in (None, "gzip"):
            raise self.fail(at, f"compressed with {item.compression!r}; gripkit packs use gzip only")
        if declared and (stored == 0 or (compressed and declared > MAX_INFLATION * stored)
                         or (not compressed and stored < declared)):
            raise self.fail(at, f"declares {declared} bytes but stores {stored}")
        return item


def _depth(value: Any) -> int:
    """Nesting depth of parsed JSON, iteratively bounded (the parser already refused runaway recursion)."""
    stack, deepest = [(value, 1)], 0
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if depth > JSON_DEPTH:
            return depth
        if isinstance(item, dict):
            stack += [(v, depth + 1) for v in item.values()]
        elif isinstance(item, list):
            stack += [(v, depth + 1) for v in item]
    return deepest


def check_images(pack: PackFile, group: Any, where: str, frames: int, agents: int) -> None:
    """Every agent's image stack: (frames, H, W, 3) uint8, one size, H×W within a tactile frame's cap."""
    size = None
    for agent in range(1, agents + 1):
        stack = pack.dataset(group, f"images_{agent}", where, kind="u", shape=(frames, None, None, 3))
        height, width = stack.shape[1:3]
        if not (0 < width <= MAX_WIDTH and 0 < height <= MAX_HEIGHT) or stack.dtype.itemsize != 1:
            raise pack.fail(f"{where}/images_{agent}", f"frames of {width}x{height} {stack.dtype}, not a tactile frame")
        if size is not None and (height, width) != size:
            raise pack.fail(f"{where}/images_{agent}", f"frames of {width}x{height}, agent 1's {size[1]}x{size[0]}")
        size = (height, width)


def pack_image_loader(path: Path, group: str, agents: int) -> Callable[[], list[tuple[np.ndarray, ...]]]:
    """The images of one checked sub-trial, frame by frame, in agent order."""

    def load() -> list[tuple[np.ndarray, ...]]:
        import h5py

        with h5py.File(path, "r") as h5:
            pack = PackFile(h5, path)
            node = h5[group]
            stacks = [pack.array(node, f"images_{a}", group, kind="u", shape=(None, None, None, 3))
                      for a in range(1, agents + 1)]
        return [tuple(stack[i] for stack in stacks) for i in range(stacks[0].shape[0])]

    return load


def pack_reference_loader(path: Path, group: str, agents: int) -> Callable[[], tuple[np.ndarray, ...]]:
    def load() -> tuple[np.ndarray, ...]:
        import h5py

        with h5py.File(path, "r") as h5:
            pack = PackFile(h5, path)
            return tuple(pack.array(h5[group], f"reference_{a}", group, kind="u", shape=(None, None, 3))
                         for a in range(1, agents + 1))

    return load
