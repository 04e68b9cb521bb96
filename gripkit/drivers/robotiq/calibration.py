"""Per-gripper calibrations (`gripkit gripper calibrate`): the position counts one gripper reads fully open and
closed, kept in a small JSON file by the gripper's serial or address, with the model they were measured on.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from gripkit.drivers.robotiq.codec import Calibration, implausible_calibration, model_profile
from gripkit.errors import ConfigError, UsageError
from gripkit.files.atomic import write_text
from gripkit.files.safe_read import MIB, FileKind, read_json


def default_calibration_path() -> Path:
    """$GRIPKIT_CALIBRATION, or ~/.config/gripkit/calibration.json."""
    override = os.environ.get("GRIPKIT_CALIBRATION")
    return Path(override) if override else Path.home() / ".config" / "gripkit" / "calibration.json"


def calibration_key(serial: str | None, port: str, slave_id: int) -> str:
    """Grippers are stored by serial number, or by "port:slave id" when the serial is not known."""
    return serial if serial else f"{port}:{slave_id}"


CALIBRATION_FILE = FileKind("a calibration file", 4 * MIB, ConfigError)
"""A few dozen bytes per gripper: 4 MiB is more than any lab's grippers."""


class CalibrationStore:
    """A small JSON file of per-gripper calibrations: {"version": 1, "grippers": {key: {...}}}."""

    VERSION = 1

    def __init__(self, path: Path | str | None = None) -> None:
        self.path = Path(path) if path is not None else default_calibration_path()

    def load(self, key: str, *, model: str | None = None) -> Calibration | None:
        """The stored calibration for `key`, None when there is none.

        With `model`, an entry recorded for another model is refused: its counts belong to other fingers. An
        entry whose counts no unit of its model reads (`implausible_calibration`) is refused too.
        """
        entry = self._read().get(key)
        if entry is None:
            return None
        try:
            calibration = Calibration(int(entry["counts_open"]), int(entry["counts_closed"]))
        except (KeyError, TypeError, ValueError, UsageError) as exc:
            raise ConfigError(f"calibration file {self.path}: entry {key!r} is malformed ({exc})") from None
        recorded = entry.get("model")
        if model is not None and recorded is not None and str(recorded).upper() != model.upper():
            raise ConfigError(
                f"calibration file {self.path}: entry {key!r} was measured on a {recorded}, this gripper is a "
                f"{model}; calibrate it again", settings=("calibrate it again",)
            )
        checked = model if model is not None else recorded
        if checked is not None:
            problem = implausible_calibration(calibration, model_profile(str(checked)))
            if problem is not None:
                raise ConfigError(
                    f"calibration file {self.path}: entry {key!r}: {problem}; calibrate it again with empty jaws",
                    settings=("calibrate it again with empty jaws",),
                )
        return calibration

    def save(self, key: str, calibration: Calibration, model: str | None = None) -> None:
        """Store (or replace) one gripper's calibration; the file is replaced atomically."""
        grippers = self._read()
        grippers[key] = {"counts_open": calibration.counts_open, "counts_closed": calibration.counts_closed}
        if model:
            grippers[key]["model"] = model
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"version": self.VERSION, "grippers": grippers}, indent=2) + "\n"
        write_text(self.path, text, overwrite=True, error=ConfigError)

    def _read(self) -> dict[str, Any]:
        try:
            data = read_json(self.path, CALIBRATION_FILE)  # bounded: a FIFO, /dev/zero or a deep nest refused
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"calibration file {self.path} cannot be read ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("grippers"), dict):
            raise ConfigError(f"calibration file {self.path} is not a gripkit calibration file")
        return data["grippers"]
