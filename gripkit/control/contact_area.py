"""Contact area c: a tactile frame against its sensor's no-contact reference, in the Mini's pixels.

Both resized to the Mini's 320×240, blurred 5×5, per-pixel largest channel difference above a threshold, a 7×7
morphological opening, the pixels counted. The baselines steer on it, the closed loop's contact watch gates on
it and collection confirms a grasp with it; kept apart from the controllers so that those need no ONNX or QP.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from gripkit.errors import UsageError

MINI_FRAME_SIZE = (320, 240)
"""(width, height) of the Mini's frames as the SDK delivers them; contact areas are in these pixels."""
CONTACT_THRESHOLD = 15.0
"""Largest per-channel difference (of 255) after a 5×5 blur that counts as contact."""
OPENING_KERNEL_PX = 7


# --------------------------------------------------------------------------- contact area
class ContactArea:
    """Contact area c per sensor against its no-contact reference (each reference prepared once).

    In uint8 throughout (resize, 5×5 blur, per-pixel largest channel difference, threshold, 7×7 opening):
    ~0.4 ms a frame where the same steps in float32 take ~5 ms, and the blur rounds like the camera's pixels.
    """

    def __init__(
        self,
        references: Sequence[np.ndarray],
        *,
        threshold: float = CONTACT_THRESHOLD,
        kernel_px: int = OPENING_KERNEL_PX,
    ) -> None:
        self._references = [_blurred(r, "reference") for r in references]
        self._threshold = threshold
        self._kernel = np.ones((kernel_px, kernel_px), np.uint8)

    def mask(self, agent_index: int, image: np.ndarray) -> np.ndarray:
        """The contact pixels (bool, 240×320) of one sensor's frame."""
        difference = cv2.absdiff(_blurred(image, "image"), self._references[agent_index])
        largest = cv2.max(cv2.max(difference[:, :, 0], difference[:, :, 1]), difference[:, :, 2])
        mask = (largest > self._threshold).astype(np.uint8)
        return cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel).astype(bool)

    def area_px(self, agent_index: int, image: np.ndarray) -> int:
        """c of one sensor's frame, in Mini pixels at 320×240 (one pixel ≈ 0.0634² mm²)."""
        return int(np.count_nonzero(self.mask(agent_index, image)))


def _blurred(image: np.ndarray, what: str) -> np.ndarray:
    """An RGB frame as uint8 at the Mini's 320×240, blurred 5×5."""
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3):
        shape = getattr(image, "shape", type(image).__name__)
        raise UsageError(f"contact area: {what} must be an RGB image (H, W, 3), got {shape}")
    if image.dtype != np.uint8:  # e.g. a reference averaged over frames
        image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    image = np.ascontiguousarray(image)
    if (image.shape[1], image.shape[0]) != MINI_FRAME_SIZE:
        image = cv2.resize(image, MINI_FRAME_SIZE, interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(image, (5, 5), 0)


def contact_mask(
    image: np.ndarray,
    reference: np.ndarray,
    *,
    threshold: float = CONTACT_THRESHOLD,
    kernel_px: int = OPENING_KERNEL_PX,
) -> np.ndarray:
    """The contact pixels (bool, 240×320) of `image` against the sensor's no-contact `reference` (RGB)."""
    return ContactArea([reference], threshold=threshold, kernel_px=kernel_px).mask(0, image)


def contact_area_px(
    image: np.ndarray,
    reference: np.ndarray,
    *,
    threshold: float = CONTACT_THRESHOLD,
    kernel_px: int = OPENING_KERNEL_PX,
) -> int:
    """Contact area c in Mini pixels at 320×240 (one pixel ≈ 0.0634² mm²)."""
    return int(np.count_nonzero(contact_mask(image, reference, threshold=threshold, kernel_px=kernel_px)))
