"""The errors gripkit raises on purpose.

Every error a user can cause or a device can produce is a `GripkitError`. The CLI prints its message as
one line and exits with its `exit_code`; anything else reaching the CLI is a bug in gripkit.

The library words its messages in its own terms: a setting by its field name (``initial_width_mm``), a step by
what it does (``the dataset's validation``). An error names those in `settings`, and the CLI writes the flag or
command a user types beside the first mention of each (`gripkit.commands._flags`), so only the CLI speaks of flags.
"""


class GripkitError(Exception):
    """Base of every error gripkit reports to a user as one readable line."""

    exit_code = 1

    settings: tuple[str, ...] = ()
    """The settings or steps the message names (each word for word), for the CLI to add their flags to."""

    def __init__(self, *args: object, settings: tuple[str, ...] = ()) -> None:
        super().__init__(*args)
        self.settings = settings


class UsageError(GripkitError):
    """Bad input: an unknown name, a value out of range, a malformed file."""

    exit_code = 2


class ConfigError(UsageError):
    """A rig, protocol, catalog or weights file that cannot be used as written."""


class LimitError(UsageError):
    """A request outside a gripper's configured opening, speed or force limits."""


class DeviceError(GripkitError):
    """A device that cannot be reached or stopped answering."""

    exit_code = 3


class DeviceNotFound(DeviceError):
    """A named port or sensor that is not on this machine."""


class DeviceTimeout(DeviceError):
    """A device that was reachable but did not answer in time."""


class GripperFault(GripkitError):
    """A gripper reports a fault (gFLT) that stops the requested action."""

    exit_code = 4

    def __init__(self, message: str, code: int, *, settings: tuple[str, ...] = ()) -> None:
        super().__init__(message, settings=settings)
        self.code = code


class SensorError(DeviceError):
    """A tactile sensor that cannot be opened or stopped delivering frames."""


class DataError(GripkitError):
    """A dataset that is missing, inconsistent, or cannot be written."""

    exit_code = 5


class TrainingError(GripkitError):
    """Training that cannot go on: a non-finite loss (diverged) or an unusable checkpoint."""

    exit_code = 6


class Interrupted(GripkitError):
    """The user stopped a command (Ctrl-C); the rig was put in its safe state."""

    exit_code = 130


def one_line(exc: BaseException) -> str:
    """A third-party exception's message as one line (whitespace squashed), or its type's name if it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__
