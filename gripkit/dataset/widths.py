"""A material preset's two widths as specs of their own, so that `gripkit collect`'s options are built from them
without loading the protocol module (its TOML and JSON readers) just to print `--help`."""

from __future__ import annotations

from gripkit.params import Param

MAX_WIDTH_MM = 300.0
"""No 2F opens wider (a 2F-140: 140 mm); the rig's limits then apply."""


def width(name: str, help: str) -> Param:  # noqa: A002 - the declaration's word
    """A width in mm a protocol or preset gives: > 0 and at most `MAX_WIDTH_MM`."""
    return Param(float, name, help=help, unit="mm", low=0, high=MAX_WIDTH_MM, low_open=True)


INITIAL_WIDTH = width("initial_width_mm", "The initial contact width.")
SLIP_OPENING = width("slip_opening_mm", "The slippage opening.")
