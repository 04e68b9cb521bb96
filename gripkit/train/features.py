"""A disk cache of frozen-backbone features, keyed by image content, backbone weights and preprocessing.

A frozen ResNet-152 costs ~0.4 s an image on this CPU, so its features are computed once per image and
reused by every later epoch and every later run over the same frames. One folder per configuration (the
hash of the backbone name, its weights file's digest and the preprocessing); inside, shards of
(keys, features) written atomically. A changed weights file or preprocessing is another folder, never a
stale hit.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from gripkit.files.atomic import atomic_path, write_failed

KEY_BYTES = 16


def image_key(image: np.ndarray) -> bytes:
    """The content key of one RGB frame (its shape and pixels)."""
    digest = hashlib.blake2b(digest_size=KEY_BYTES)
    digest.update(repr(image.shape).encode())
    digest.update(np.ascontiguousarray(image).tobytes())
    return digest.digest()


def file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gripkit" / "features"


class FeatureCache:
    """Features of one configuration; `get` returns what is cached, `put` adds and `flush` writes a shard."""

    def __init__(self, root: Path, config: dict) -> None:
        text = json.dumps(config, sort_keys=True)
        self.folder = Path(root) / hashlib.sha256(text.encode()).hexdigest()[:24]
        self._config_text = text
        self._known: dict[bytes, np.ndarray] = {}
        self._pending_keys: list[bytes] = []
        self._pending: list[np.ndarray] = []
        if self.folder.is_dir():
            for shard in sorted(self.folder.glob("shard_*.npz")):
                self._load(shard)

    def _load(self, shard: Path) -> None:
        try:
            with np.load(shard, allow_pickle=False) as data:
                keys, values = data["keys"], data["features"]
        except Exception:  # noqa: BLE001 - a damaged shard is only a cache miss
            return
        for key, value in zip(keys, values, strict=False):
            self._known[bytes(key)] = value

    @property
    def pending(self) -> int:
        return len(self._pending)

    def get(self, key: bytes) -> np.ndarray | None:
        return self._known.get(key)

    def put(self, key: bytes, features: np.ndarray) -> None:
        self._known[key] = features
        self._pending_keys.append(key)
        self._pending.append(features)

    def flush(self) -> None:
        """Write what was added since the last flush as a new shard (temporary file, fsync, rename)."""
        if not self._pending:
            return
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            (self.folder / "config.json").write_text(self._config_text)
            number = len(list(self.folder.glob("shard_*.npz")))
            final = self.folder / f"shard_{number:05d}_{os.getpid()}.npz"
            keys = np.frombuffer(b"".join(self._pending_keys), dtype=np.uint8).reshape(-1, KEY_BYTES)
            with atomic_path(final) as tmp, open(tmp, "wb") as handle:  # a new shard: never replaces one
                np.savez(handle, keys=keys, features=np.stack(self._pending).astype(np.float32))
        except OSError as exc:
            raise write_failed(self.folder, exc) from None
        self._pending_keys.clear()
        self._pending.clear()
