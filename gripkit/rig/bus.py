"""The rig file's settings of a gripper's link and model (`slave_id`, `baud`, `model`) as specs, in a module the CLI
imports for `--help` (the rig file's loader, `rig.config`, loads the driver): every --slave-id, --baud and
--model is built from them."""

from gripkit.drivers.robotiq.bus import (
    DEFAULT_BAUD,
    DEFAULT_MODEL,
    DEFAULT_SLAVE_ID,
    MODELS,
    SLAVE_ID_HIGH,
    SLAVE_ID_LOW,
)
from gripkit.params import Param

SLAVE_ID = Param(int, "slave_id", DEFAULT_SLAVE_ID, "Modbus slave id of the gripper.", low=SLAVE_ID_LOW,
                 high=SLAVE_ID_HIGH)
BAUD = Param(int, "baud", DEFAULT_BAUD, "RS-485 baud rate.", "baud", low=1200, high=1_000_000)
"""Below 1200 no RS-485 adapter runs, above 1 Mbaud no Robotiq does."""
MODEL = Param(str, "model", DEFAULT_MODEL, "Gripper model.", choices=MODELS)
"""The names the codec's profiles are keyed by (a command line takes them in any case, as the codec reads them)."""
