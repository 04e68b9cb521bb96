"""Range checks of the numbers typed on the command line, worded like the checks of the files.

click turns `nan`, `inf` and `1e300` into floats and any run of digits into an int without complaint, so
an option that is only tested for `> 0` lets through values that divide by zero, overflow, or make a command
run for ever. Every numeric option states its sane range here, is checked before anything opens or moves,
and a bad value is one line naming the option, the value and the range.
"""

from __future__ import annotations

from gripkit.control.defaults import HOLD, LOOP_RATE, MAX_WAIT_S
from gripkit.drivers.robotiq.codec import PROFILES
from gripkit.evaluate.defaults import JOBS as JOBS
from gripkit.evaluate.defaults import RUNS as RUNS
from gripkit.evaluate.defaults import SEED as EVALUATE_SEED
from gripkit.params import Param, check_flag
from gripkit.rig.bus import BAUD as BAUD
from gripkit.rig.bus import SLAVE_ID as SLAVE_ID
from gripkit.sim.latency import FRAME_LATENCY_MS as FRAME_LATENCY_MS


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


SEED = Span(EVALUATE_SEED.low, EVALUATE_SEED.high, integer=True)
"""numpy's seeds: non-negative and 32-bit (declared with evaluate's base seed)."""
WAIT_S = Span(0, MAX_WAIT_S, "s", low_open=True)
"""A wait for activation, motion or a grasp: a positive time of at most ten minutes."""
TCP_PORT = Span(0, 65535, integer=True)
WIDTH_MM = Span(0, 300, "mm")
"""Any opening a 2F-85 or 2F-140 (140 mm stroke) could be asked for, with room; the model's limits follow."""
STIFFNESS_N_MM = Span(0, 10_000, "N/mm", low_open=True)
"""From foam (0.1 N/mm) to wood and steel parts (10^4 N/mm is far stiffer than the gel in series with it)."""
TRIALS = Span(1, 10_000, integer=True)
LOOP_RATE_HZ = LOOP_RATE
HOLD_S = HOLD
SPEED_MM_S = Span(0, max(profile.max_speed_mm_s for profile in PROFILES.values()), "mm/s")
"""A finger speed any supported model can do (0 where an option means "off"); a rig's own limit follows."""


def check(option: str, value: float | None, span: Param) -> None:
    """A command-line value against a named range of this module (or the rig file's `SLAVE_ID`, `BAUD`)."""
    check_flag(span, value, option)
