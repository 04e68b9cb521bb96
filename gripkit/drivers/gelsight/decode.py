"""A GelSight Mini's raw frame → the SDK's RGB frame (BGR→RGB, crop 15 % per side, resize to 320×240)."""

from __future__ import annotations

import cv2
import numpy as np

from gripkit.errors import UsageError

FRAME_SIZE = (320, 240)
CROP_FRACTION = 0.15


class FrameDecoder:
    """Raw frame → the SDK's RGB frame: decode, BGR→RGB, crop `crop_fraction` per side, resize to `frame_size`.

    After the first frame has told it the capture size, it decodes JPEGs at the largest libjpeg reduction
    (1/2, 1/4, 1/8) whose crop still covers `frame_size`."""

    _REDUCED = ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4), (2, cv2.IMREAD_REDUCED_COLOR_2))

    def __init__(self, frame_size: tuple[int, int] = FRAME_SIZE, crop_fraction: float = CROP_FRACTION) -> None:
        width, height = int(frame_size[0]), int(frame_size[1])
        if width < 1 or height < 1:
            raise UsageError(f"frame size must be positive, got {frame_size}")
        if not 0 <= crop_fraction < 0.5:
            raise UsageError(f"crop fraction must lie in [0, 0.5), got {crop_fraction}")
        self.frame_size = (width, height)
        self.crop_fraction = float(crop_fraction)
        self._flag = cv2.IMREAD_COLOR

    def decode(self, raw: np.ndarray) -> np.ndarray | None:
        """The RGB frame, or None if `raw` is not a decodable image."""
        if raw.ndim == 1:
            first = self._flag == cv2.IMREAD_COLOR
            bgr = cv2.imdecode(raw, self._flag)
            if bgr is None:
                return None
            if first:
                self._flag = self._reduced_flag(bgr.shape[1], bgr.shape[0])
        elif raw.ndim == 3 and raw.shape[2] == 3:
            bgr = raw
        else:
            return None
        height, width = bgr.shape[:2]
        dy, dx = round(height * self.crop_fraction), round(width * self.crop_fraction)
        cropped = bgr[dy:height - dy, dx:width - dx]
        resized = cv2.resize(cropped, self.frame_size, interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(resized, cv2.COLOR_BGR2RGB)

    def _reduced_flag(self, width: int, height: int) -> int:
        keep = 1 - 2 * self.crop_fraction
        for factor, flag in self._REDUCED:
            if width * keep / factor >= self.frame_size[0] and height * keep / factor >= self.frame_size[1]:
                return flag
        return cv2.IMREAD_COLOR
