"""What the dataset validator finds and what it knows while it walks the folder: the findings (problems and notes,
each naming a path relative to the root) and the dataset's facts every check reads (format version, agents,
protocol, whether it was imported), gathered by `validate.py` before the per-trial checks run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripkit.dataset import read_json_object
from gripkit.dataset.protocol import Protocol
from gripkit.errors import DataError


@dataclass(frozen=True)
class Problem:
    """One finding: where (relative to the dataset root) and what, with the settings or steps `what` names, for the
    commands that print it to add their flags (as the CLI does to an error's line)."""

    path: str
    what: str
    settings: tuple[str, ...] = field(default=(), compare=False)

    def __str__(self) -> str:
        return f"{self.path}: {self.what}"


@dataclass
class Report:
    """What `check_dataset` found: problems (the dataset is inconsistent) and notes (interrupted data)."""

    problems: list[Problem] = field(default_factory=list)
    notes: list[Problem] = field(default_factory=list)
    trials: int = 0
    sub_trials: int = 0
    pairs: int = 0
    images: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems


Folder = tuple[int, str, int | None]
"""A checked sub-trial folder: index, its `SubTrialKind`, active agent (None if unreadable)."""


class Checking:
    """The validator's state: its findings so far, the dataset's facts, the images to decode and the trial.json
    of every trial (the index and the contact check read them)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.report = Report()
        self.protocol: Protocol | None = None
        self.images: list[Path] = []
        self.trial_meta: dict[str, dict[str, Any]] = {}
        self.version = 2
        self.agents = 2
        self.imported = False
        """An imported dataset ("source" in dataset.json) has no protocol, times, jitter or reference frames."""
        self.progress: Callable[[int, int], None] | None = None
        """Told (images decoded, images to decode) as the images are checked."""

    def rel(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix() if path != self.root else "."

    def problem(self, path: Path, what: str, *, settings: tuple[str, ...] = ()) -> None:
        self.report.problems.append(Problem(self.rel(path), what, settings))

    def note(self, path: Path, what: str, *, settings: tuple[str, ...] = ()) -> None:
        self.report.notes.append(Problem(self.rel(path), what, settings))

    def load(self, path: Path, what: str) -> dict[str, Any] | None:
        """A JSON object, or None with the problem recorded."""
        try:
            return read_json_object(path, what)
        except DataError as exc:
            self.problem(path, str(exc).removeprefix(f"{path}: "))
            return None

    def agent_numbers(self) -> tuple[int, ...]:
        return tuple(range(1, self.agents + 1))

    def agent_choice(self) -> str:
        return " or ".join(str(a) for a in self.agent_numbers())


def finite_number(value: Any) -> bool:
    """A real JSON number (not a bool) that is finite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
