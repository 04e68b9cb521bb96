"""The dataset's images: lossless RGB PNG, encoded fast (cv2 releases the GIL, so encoder threads run in
parallel) and decoded back to RGB; cv2 is imported on first use."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset.png_check import PNG_FILE, png_problem
from gripkit.errors import DataError
from gripkit.files.safe_read import read_bytes

_PNG_PARAMS: list[int] = []  # filled on first use: cv2 is imported lazily


def encode_png(image_rgb: np.ndarray) -> bytes:
    """Lossless PNG of an RGB image, with a fast filter and compression (cv2 releases the GIL)."""
    import cv2

    if not _PNG_PARAMS:
        _PNG_PARAMS.extend(
            [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
             cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
        )
    ok, data = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), _PNG_PARAMS)
    if not ok:
        raise ValueError("PNG encoding failed")
    return data.tobytes()


def load_png(path: Path) -> np.ndarray:
    """Read one dataset image as RGB; a missing or undecodable file is a `DataError` naming it."""
    import cv2

    try:
        raw = read_bytes(Path(path), PNG_FILE)  # bounded: a FIFO or /dev/zero is refused unread
    except OSError as exc:  # read ourselves: cv2.imread would print its own warning line for a missing file
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    problem = png_problem(raw)  # before decoding: bounded memory, and libpng stays silent
    if problem is not None:
        raise DataError(f"{path}: {problem}")
    image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(f"{path}: not a decodable PNG")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def check_image(image: Any, what: str) -> np.ndarray:
    """The image itself if it is an RGB uint8 array (H, W, 3); anything else is a `DataError` saying so."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise DataError(f"{what} must be an RGB uint8 array (H, W, 3), got {type(image).__name__} {shape}")
    return image
