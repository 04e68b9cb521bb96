"""Range checks of the numbers typed on the command line, worded like the checks of the files.

click turns `nan`, `inf` and `1e300` into floats and any run of digits into an int without complaint, so
an option that is only tested for `> 0` lets through values that divide by zero, overflow, or make a command
run for ever. Every numeric option is checked before anything opens or moves, and a bad value is one line
naming the option, the value and the range. Most options are built from, and checked by, the spec that declares
their default in the library (`gripkit.params`, docs/parameters.md); the ranges here are the command line's own:
a TCP port, and an opening before the gripper's model and limits are known.
"""

from __future__ import annotations

from gripkit.params import Param, check_flag


def Span(
    low: float, high: float, unit: str = "", *, low_open: bool = False, integer: bool = False,
) -> Param:
    """An allowed range: `low`..`high`, `low` itself excluded when `low_open`; `integer` refuses fractions."""
    return Param(int if integer else float, unit=unit, low=low, high=high, low_open=low_open)


def check_range(
    option: str, value: float | None, low: float, high: float, unit: str = "", *, low_open: bool = False,
    integer: bool = False,
) -> None:
    """Raise `UsageError` "OPTION must be … in LOW..HIGH UNIT, got VALUE" unless `value` is None or in range."""
    check_flag(Span(low, high, unit, low_open=low_open, integer=integer), value, option)


TCP_PORT = Span(0, 65535, integer=True)
WIDTH_MM = Span(0, 300, "mm")
"""Any opening a 2F-85 or 2F-140 (140 mm stroke) could be asked for, with room; the model's limits follow."""


def check(option: str, value: float | None, span: Param) -> None:
    """A command-line value against a named range of this module."""
    check_flag(span, value, option)
