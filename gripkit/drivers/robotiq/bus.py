"""The Modbus RTU bus's numbers a gripper answers on, the models and the driver's force default, in a module that
imports nothing: the codec, the transport, the driver and the emulator read them, and the CLI builds its options
(slave id, baud, model, force) from them without loading the driver (numpy)."""

SLAVE_ID_LOW, SLAVE_ID_HIGH = 1, 247
"""Modbus RTU slave addresses (0 is broadcast, 248..255 reserved): every check of a slave id reads these."""
DEFAULT_SLAVE_ID = 9
"""A Robotiq gripper's address out of the box."""
DEFAULT_BAUD = 115200
"""A Robotiq gripper's RS-485 rate out of the box."""

MODELS = ("2F-85", "2F-140")
"""The Robotiq 2F models the driver knows: the codec's profiles are keyed by these names."""
DEFAULT_MODEL = MODELS[0]
"""The model a gripper is taken for where nothing names one."""
DEFAULT_FORCE_PCT = 25.0
"""The force setting (percent of the model's range) a motion asks for unless told, within the gripper's limit."""
