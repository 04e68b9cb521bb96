"""Is this tactile frame a sensor showing its gel, and does the gel show contact? One check for the grasp
confirmation, the validator and the routine's light-contact watch, so that a dead sensor is never contact.

A frame is compared with its sensor's no-contact reference (and, where given, with the frame before it):
too dark or washed out to show the gel (DARK, SATURATED), the same picture as the frame before (FROZEN: a
stalled camera), the whole view moved or changed (SHIFTED: the camera or gel moved, or the reference is not
this view), else CONTACT where a compact region changed and still looks like lit gel, else NO_CONTACT. Any
difference against the reference used to count as contact, so a black frame was a firm grasp.

Pure numpy/OpenCV at half the Mini's resolution (160x120), well under 1 ms a frame
(`benches/bench_frame_check.py`); pixel counts and offsets are in Mini pixels at 320x240.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

from gripkit.errors import UsageError

MINI_WIDTH_PX = 320
WORK_SIZE = (160, 120)
"""(width, height) the check runs at: half the Mini's 320x240, each pixel standing for 2x2 Mini pixels."""
_MINI_PX_PER_WORK_PX = 4
SHIFT_SIZE = (80, 60)
"""The grey image the whole view's shift is measured on (phase correlation: 0.07 ms here, 0.5 ms at 160x120)."""

DARK_LEVEL = 30.0
"""Mean grey level (of 255) below which a frame shows no lit gel: a dead LED, a covered lens, a black frame."""
DARK_FRACTION = 0.4
DARK_SHARE = 0.05
DARK_CELLS = (16, 12)
"""A frame is dark too where more than DARK_SHARE of it kept less than DARK_FRACTION of the reference's light
(a dead half, a black band or patch): an imprint's shading never darkens the gel that far."""
CLIPPED_LEVEL = 250
CLIPPED_SHARE = 0.25
"""A frame with more than this share of its pixels at CLIPPED_LEVEL or above in some channel is saturated."""
FLAT_STD = 4.0
"""Grey standard deviation below which a frame is one flat colour (no markers, no gel): the Mini's frames
hold a marker grid, never below ~20."""

FROZEN_MEAN_LEVEL = 0.25
"""Identical to the frame before when its pixels differ from it by less than this on average (0-255): noise
alone moves a live camera's frames by more than 1 level on average (real GelSight frames >= 1.02, the
simulated sensor >= 1.16)."""
FROZEN_RUN = 2
"""Frames in a row, each FROZEN against the one before, that make a stalled camera: one alone can be a
camera delivering a frame twice (or the simulated sensor drawing the same noise twice, 1 in 2,401)."""

CHANGE_LEVEL = 8.0
"""A pixel has changed when some channel differs from the reference by more than this (0-255) after the
frame's overall colour is matched to the reference's: a first touch is light."""
CONTACT_MIN_PX = 200
"""Changed Mini pixels that make contact. The simulated gel block at the grasp shows >= 3,700, the rigid
blocks more; a frame with nothing pressed 0 (real no-contact GelSight frames: 0 against their median)."""

SHIFT_PEAK = 0.3
SHIFT_LARGE_PX = 8.0
"""A whole-view offset from the reference this large (Mini px), with a phase-correlation peak of SHIFT_PEAK or
more (0..1), is a moved view, imprint or not: a moved copy of the reference peaks at 0.4-0.98, while real
contact shears the gel by at most ~5 px where it presses (LeTac frames: <= 5.4 px at a peak >= 0.3; simulated:
<= 2.5 px) and a frame of another scene peaks below 0.1."""
SHIFT_MIN_PX = 1.0
REALIGNED_SHARE = 0.3
"""A smaller offset (from SHIFT_MIN_PX) with such a peak is a moved view when moving the frame back removes
most of its change (what is left is under CONTACT_MIN_PX or REALIGNED_SHARE of it): a contact keeps its imprint
when realigned."""


class FrameFinding(enum.Enum):
    """What one frame shows, against its sensor's no-contact reference."""

    CONTACT = "contact"
    NO_CONTACT = "no contact"
    DARK = "dark"
    SATURATED = "saturated"
    FROZEN = "frozen"
    SHIFTED = "shifted"

    @property
    def sensor_fault(self) -> bool:
        """The frame does not show the gel as the reference did: nothing can be read from it."""
        return self not in (FrameFinding.CONTACT, FrameFinding.NO_CONTACT)


@dataclass(frozen=True)
class FrameCheck:
    """A frame's finding and the measurements behind it (for the one line that reports it)."""

    finding: FrameFinding
    brightness: float
    """Mean grey level of the frame, 0-255."""
    changed_px: int
    """Mini pixels (at 320x240) that differ from the reference after its overall colour is matched."""
    shift_px: tuple[float, float] = (0.0, 0.0)
    """The whole view's offset (x, y) from the reference, in Mini pixels (0, 0 when it was not measured)."""

    def describe(self) -> str:
        """The finding in words, with the number that decided it."""
        if self.finding is FrameFinding.DARK:
            return f"dark frame (mean brightness {self.brightness:.0f} of 255): is the sensor lit and connected?"
        if self.finding is FrameFinding.SATURATED:
            return f"saturated or blank frame (mean brightness {self.brightness:.0f} of 255): no gel visible"
        if self.finding is FrameFinding.FROZEN:
            return "frozen frame (identical to the one before): the camera stopped delivering new images"
        if self.finding is FrameFinding.SHIFTED:
            dx, dy = self.shift_px
            return (f"the whole view moved by ({dx:+.0f}, {dy:+.0f}) px against the no-contact reference "
                    f"({self.changed_px} px changed): did the camera or gel move?")
        if self.finding is FrameFinding.CONTACT:
            return f"contact ({self.changed_px} px changed against the reference)"
        return f"no contact ({self.changed_px} px changed against the reference, {CONTACT_MIN_PX} needed)"


def classify_frame(reference: np.ndarray, frame: np.ndarray, previous: np.ndarray | None = None) -> FrameFinding:
    """What `frame` (RGB) shows against its sensor's no-contact `reference`; `previous` (the same sensor's frame
    before it) also catches a frozen camera."""
    return FrameChecker(reference).check(frame, previous).finding


def check_frame(reference: np.ndarray, frame: np.ndarray, previous: np.ndarray | None = None) -> FrameCheck:
    """`classify_frame` with its measurements."""
    return FrameChecker(reference).check(frame, previous)


class FrameChecker:
    """The check against one reference, prepared once (a routine checks many frames against one reference)."""

    def __init__(self, reference: np.ndarray) -> None:
        self._base = _View(reference, "reference")

    @property
    def reference_shape(self) -> tuple[int, ...]:
        return tuple(self._base.frame.shape)

    def check(self, frame: np.ndarray, previous: np.ndarray | None = None) -> FrameCheck:
        view, base = _View(frame, "frame"), self._base
        mean, std = cv2.meanStdDev(view.grey)
        brightness, spread = float(mean[0, 0]), float(std[0, 0])

        def found(finding: FrameFinding, changed: int = 0, shift: tuple[float, float] = (0.0, 0.0)) -> FrameCheck:
            return FrameCheck(finding, brightness, changed, shift)

        if brightness < DARK_LEVEL or _share(view.cells < DARK_FRACTION * base.cells) > DARK_SHARE:
            return found(FrameFinding.DARK)
        if _share(_largest_channel(view.image) >= CLIPPED_LEVEL) > CLIPPED_SHARE or (
                spread < FLAT_STD and brightness >= 128):
            return found(FrameFinding.SATURATED)
        if spread < FLAT_STD:
            return found(FrameFinding.DARK)  # one dim flat colour: no lit gel either
        if previous is not None and _same_picture(view.frame, previous):
            return found(FrameFinding.FROZEN)

        changed = _changed_px(view, base)
        dx, dy, peak = _whole_view_shift(base.small, view.small)
        moved = max(abs(dx), abs(dy))
        if peak >= SHIFT_PEAK and moved >= SHIFT_MIN_PX and _markers_alone_moved(base, view):
            moved = 0.0  # the gel's shear under a contact that covers the pad: the camera and its light stayed
        if peak >= SHIFT_PEAK and moved >= SHIFT_LARGE_PX:
            return found(FrameFinding.SHIFTED, changed, (dx, dy))
        if peak >= SHIFT_PEAK and moved >= SHIFT_MIN_PX and changed >= CONTACT_MIN_PX:
            margin = int(moved / 2) + 2  # the edges the realigned frame does not cover are not compared
            inside = _changed_px(view, base, margin=margin)
            realigned = _changed_px(_View(_moved(view.image, -dx, -dy), "frame"), base, margin=margin)
            if inside >= CONTACT_MIN_PX and realigned < max(CONTACT_MIN_PX, REALIGNED_SHARE * inside):
                return found(FrameFinding.SHIFTED, changed, (dx, dy))  # moved back, it is the reference's view
        if changed < CONTACT_MIN_PX:
            return found(FrameFinding.NO_CONTACT, changed)
        return found(FrameFinding.CONTACT, changed)


class _View:
    """One RGB image as the check reads it: uint8 at the working size, its grey, the colour of a coarse grid
    (for matching medians), the grey of 20x20-px cells (for dark patches) and the small grey for the shift."""

    def __init__(self, image: np.ndarray, what: str) -> None:
        if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3):
            shape = getattr(image, "shape", type(image).__name__)
            raise UsageError(f"frame check: {what} must be an RGB image (H, W, 3), got {shape}")
        if image.dtype != np.uint8:  # e.g. a reference averaged over frames
            image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        self.frame = np.ascontiguousarray(image)
        self.image = self.frame if image.shape[:2] == WORK_SIZE[::-1] else cv2.resize(
            self.frame, WORK_SIZE, interpolation=cv2.INTER_AREA)
        self.grey = cv2.cvtColor(self.image, cv2.COLOR_RGB2GRAY)
        self.medians = np.median(cv2.resize(self.image, (40, 30), interpolation=cv2.INTER_AREA).reshape(-1, 3),
                                 axis=0)
        self.small = cv2.resize(self.grey, SHIFT_SIZE, interpolation=cv2.INTER_AREA).astype(np.float32)
        self.cells = cv2.resize(self.small, DARK_CELLS, interpolation=cv2.INTER_AREA)


_MARKER_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
"""A closing this size fills the Mini's marker dots (about 4 px across at the work size) from their surroundings."""
_KERNEL = np.ones((3, 3), np.uint8)
"""The opening that drops isolated changed pixels (3x3 here is about the 7x7 of the Mini's full resolution)."""


def _share(mask: np.ndarray) -> float:
    return cv2.countNonZero(mask.astype(np.uint8)) / mask.size


def _largest_channel(image: np.ndarray) -> np.ndarray:
    red, green, blue = cv2.split(image)
    return cv2.max(cv2.max(red, green), blue)


def _same_picture(frame: np.ndarray, previous: np.ndarray) -> bool:
    """Bit for bit or nearly the frame before, at full resolution."""
    if not isinstance(previous, np.ndarray) or previous.shape != frame.shape or previous.dtype != frame.dtype:
        raise UsageError(f"frame check: previous must be a frame like this one ({frame.shape} {frame.dtype})")
    return cv2.norm(frame, np.ascontiguousarray(previous), cv2.NORM_L1) < FROZEN_MEAN_LEVEL * frame.size


def _changed_px(view: _View, base: _View, *, margin: int = 0) -> int:
    """Mini pixels that differ from the reference once each channel's median is matched to the reference's (a
    light a few percent brighter or dimmer is not contact; medians of a coarse grid, so an imprint does not move
    them), isolated pixels dropped; `margin` work pixels at the edges are not counted."""
    gain = np.diag((base.medians + 1.0) / (view.medians + 1.0)).astype(np.float32)
    matched = cv2.transform(view.image, gain)  # rounded, clipped to 0..255
    mask = cv2.threshold(_largest_channel(cv2.absdiff(matched, base.image)), CHANGE_LEVEL, 1, cv2.THRESH_BINARY)[1]
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _KERNEL)
    if margin:
        mask = mask[margin:-margin, margin:-margin]
    return int(cv2.countNonZero(mask)) * _MINI_PX_PER_WORK_PX


def _unmarked(view: _View) -> np.ndarray:
    """The small grey view with the marker dots filled from their surroundings: the illumination and the frame."""
    closed = cv2.morphologyEx(view.grey, cv2.MORPH_CLOSE, _MARKER_KERNEL)
    return cv2.resize(closed, SHIFT_SIZE, interpolation=cv2.INTER_AREA).astype(np.float32)


def _markers_alone_moved(base: _View, view: _View) -> bool:
    """Whether, with the markers filled in, the view is confidently where the reference's is: then what moved is
    the gel's marker pattern (shear under a heavy load), not the camera. Real frames whose light is too smooth to
    correlate give no confident peak, and the shift of the whole view stands."""
    dx, dy, peak = _whole_view_shift(_unmarked(base), _unmarked(view))
    return peak >= SHIFT_PEAK and max(abs(dx), abs(dy)) < SHIFT_MIN_PX


def _moved(image: np.ndarray, dx_px: float, dy_px: float) -> np.ndarray:
    """The work image moved by (dx, dy) Mini pixels."""
    half = np.float32([[1, 0, dx_px / 2], [0, 1, dy_px / 2]])
    return cv2.warpAffine(image, half, WORK_SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _whole_view_shift(base_small: np.ndarray, small: np.ndarray) -> tuple[float, float, float]:
    """(dx, dy) in Mini pixels and the correlation peak (0..1) of the whole view against the reference: phase
    correlation at 80x60; an offset worth a look is refined once on the realigned image (the first estimate falls
    ~10 % short), and its peak is the first one's (a realignment by a spurious offset can peak by itself)."""
    (dx, dy), peak = cv2.phaseCorrelate(base_small, small, _window())
    scale = MINI_WIDTH_PX / SHIFT_SIZE[0]
    if peak >= SHIFT_PEAK and max(abs(dx), abs(dy)) * scale >= 0.75 * SHIFT_MIN_PX:
        back = np.float32([[1, 0, -dx], [0, 1, -dy]])
        realigned = cv2.warpAffine(small, back, SHIFT_SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        (ex, ey), _ = cv2.phaseCorrelate(base_small, realigned, _window())
        dx, dy = dx + ex, dy + ey
    return float(dx * scale), float(dy * scale), float(peak)


@cache
def _window() -> np.ndarray:
    return cv2.createHanningWindow(SHIFT_SIZE, cv2.CV_32F)
