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
    split: tuple[int, int, tuple[str, ...]] | None = None
    """Demos in train and in valid, and the validation trials; None for a format with no split."""

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {"out": str(self.out), "episodes": self.episodes, "frames": self.frames}
        if self.split is not None:
            train, valid, trials = self.split
            data.update({"train": train, "valid": valid, "valid_trials": list(trials)})
        return data
