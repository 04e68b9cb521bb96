"""How one gripper is driven by hand (`gripkit.rig.assembly.open_gripper`, then the driver's activate, calibrate
and move): the wait, the finger speed and the force setting, as specs in a module that imports only the spec
module and light constants, so the CLI builds `gripkit gripper`'s options from them without loading the
driver (numpy)."""

from gripkit.control.defaults import MAX_WAIT_S
from gripkit.drivers.robotiq.bus import DEFAULT_FORCE_PCT
from gripkit.params import Param

HAND_WAIT_S = 10.0
"""A command's wait for activation or a motion. The driver's own calls wait 5 s unless told (docs/parameters.md:
two callers, two numbers, for now)."""

TIMEOUT = Param(float, "timeout_s", HAND_WAIT_S, "How long to wait for activation or motion.", "s", low=0,
                high=MAX_WAIT_S, low_open=True)
SPEED = Param(float, "speed_mm_s", None, "Finger speed (default: half the model's top speed, within the gripper's "
              "limit).", "mm/s", low=0, low_open=True, optional=True)
"""Finite and positive here; the model's own range and the rig file's limit are checked once the model is known."""
FORCE = Param(float, "force_pct", DEFAULT_FORCE_PCT, "Force setting, as the rig file's max_force_pct (whose limit "
              "also caps the default).", "%", low=0, high=100)
"""The driver's default (`gripkit.drivers.robotiq.bus.DEFAULT_FORCE_PCT`): a motion that gives none asks for it."""
