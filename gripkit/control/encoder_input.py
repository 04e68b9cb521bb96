"""What the encoder is fed: the frame as the sensor gives it, or the frame minus that sensor's no-contact
reference (taken before each grasp). Importing nothing, so the training settings can name the choices."""

from __future__ import annotations

from enum import StrEnum


class EncoderInput(StrEnum):
    FRAME = "frame"
    """The RGB frame (the paper's input)."""
    DIFFERENCE = "difference"
    """The frame minus the sensor's no-contact reference: what contact changed, whatever the sensor's own
    shading (the paper's limitation 1: sensors differ)."""
