"""Every PNG the dataset references is whole, decodes within bounded memory, is 8-bit RGB, and all share one size."""

from __future__ import annotations

from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from gripkit.dataset.png_check import PNG_FILE, png_problem
from gripkit.dataset.validate.state import Checking
from gripkit.errors import DataError
from gripkit.files.safe_read import read_bytes

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"


def check_images(ctx: Checking) -> None:
    """Every referenced PNG is whole, decodes, and all have one size (decoded on two threads)."""
    shapes: list[tuple[int, ...] | str] = []
    total = len(ctx.images)
    with ThreadPoolExecutor(max_workers=2) as pool:
        for shape in pool.map(image_shape, ctx.images):
            shapes.append(shape)
            if ctx.progress is not None and (len(shapes) % 50 == 0 or len(shapes) == total):
                ctx.progress(len(shapes), total)
    ctx.report.images = len(ctx.images)
    decoded = [(p, s) for p, s in zip(ctx.images, shapes, strict=True) if not isinstance(s, str)]
    for path, shape in zip(ctx.images, shapes, strict=True):
        if isinstance(shape, str):
            ctx.problem(path, shape)
    if not decoded:
        return
    common = Counter(s for _, s in decoded).most_common(1)[0][0]
    for path, shape in decoded:
        if shape != common:
            ctx.problem(path, f"image is {shape[1]}x{shape[0]}, the dataset's images are {common[1]}x{common[0]}")


def image_shape(path: Path) -> tuple[int, ...] | str:
    """The decoded shape of a PNG, or what is wrong with it."""
    import cv2
    import numpy as np

    try:
        data = read_bytes(path, PNG_FILE)  # bounded: a FIFO named like a frame is refused, not waited on
    except OSError as exc:
        return f"cannot read ({exc.strerror or exc})"
    except DataError as exc:
        return str(exc).removeprefix(f"{path}: ")
    if not data.startswith(_PNG_SIGNATURE):
        return "not a PNG file"
    if not data.endswith(_PNG_END):
        return "truncated PNG (no end chunk)"
    problem = png_problem(data)  # before decoding: bounded memory, and libpng stays silent
    if problem is not None:
        return problem
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        return "PNG does not decode (corrupt)"
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        return f"not an 8-bit RGB image (shape {image.shape}, {image.dtype})"
    return tuple(image.shape)
