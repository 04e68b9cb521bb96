"""The rig file's link settings of a gripper (`slave_id`, `baud`) as specs, in a module the CLI imports for
`--help` (the rig file's loader, `rig.config`, loads the driver): every --slave-id and --baud is built from them."""

from gripkit.drivers.robotiq.bus import DEFAULT_BAUD, DEFAULT_SLAVE_ID, SLAVE_ID_HIGH, SLAVE_ID_LOW
from gripkit.params import Param

SLAVE_ID = Param(int, "slave_id", DEFAULT_SLAVE_ID, "Modbus slave id of the gripper.", low=SLAVE_ID_LOW,
                 high=SLAVE_ID_HIGH)
BAUD = Param(int, "baud", DEFAULT_BAUD, "RS-485 baud rate.", "baud", low=1200, high=1_000_000)
"""Below 1200 no RS-485 adapter runs, above 1 Mbaud no Robotiq does."""
