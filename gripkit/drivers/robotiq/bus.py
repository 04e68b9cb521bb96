"""The Modbus RTU bus's numbers a gripper answers on, in a module that imports nothing: the codec, the
transport and the emulator read them, and the CLI builds its --slave-id and --baud from them without loading
the driver (numpy)."""

SLAVE_ID_LOW, SLAVE_ID_HIGH = 1, 247
"""Modbus RTU slave addresses (0 is broadcast, 248..255 reserved): every check of a slave id reads these."""
DEFAULT_SLAVE_ID = 9
"""A Robotiq gripper's address out of the box."""
DEFAULT_BAUD = 115200
"""A Robotiq gripper's RS-485 rate out of the box."""
