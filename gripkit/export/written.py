"""What an export wrote, for the command's summary line and --json."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Written:
    """What an export wrote, for the command's summary line."""

    out: Path
    episodes: int
    frames: int
    train: int
    valid: int
    valid_trials: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"out": str(self.out), "episodes": self.episodes, "frames": self.frames, "train": self.train,
                "valid": self.valid, "valid_trials": list(self.valid_trials)}
