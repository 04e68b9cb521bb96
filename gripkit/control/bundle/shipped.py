"""The demo weights that ship inside the package, for the simulated rig only.

Trained by `scripts/build_demo_weights.py` (gripkit collect --sim on the four training blocks and `empty`, then
gripkit train, backbone small) so that `run-controller --sim`, `replay` and `evaluate` run a trained controller
without a weights file. Trained on simulated frames: they will not transfer to a real GelSight Mini.
"""

from __future__ import annotations

import logging
from pathlib import Path

from gripkit.console import note
from gripkit.control.defaults import ControllerKind
from gripkit.errors import ConfigError

log = logging.getLogger(__name__)

DEMO_DIR = Path(__file__).resolve().parent / "demo"
DEMO_FILES = {ControllerKind.TWO_AGENT: "two_agent.npz", ControllerKind.SINGLE: "single.npz"}
REBUILD = "python scripts/build_demo_weights.py"


def demo_weights_path(kind: ControllerKind) -> Path:
    """The shipped bundle of a learned `kind`; refused with one line if this install lacks it."""
    if kind not in DEMO_FILES:
        raise ConfigError(f"no demo weights of kind {kind!r} ship with gripkit (kinds: {', '.join(DEMO_FILES)})")
    path = DEMO_DIR / DEMO_FILES[kind]
    if not path.is_file():
        raise ConfigError(f"the shipped {kind} demo weights are missing from this install ({path}): give a weights "
                          f"file, or rebuild them with `{REBUILD}`", settings=("a weights file",))
    return path


def announce_demo(kinds: list[ControllerKind] | tuple[ControllerKind, ...]) -> None:
    """The one line that says a command runs the shipped demo weights because none were given."""
    which = " and ".join(kinds)
    verb = "runs" if len(kinds) == 1 else "run"
    note(log, f"no weights given: {which} {verb} the shipped demo weights (trained on simulated frames by "
         "scripts/build_demo_weights.py; they will not transfer to a real Mini)")


def weights_label(path: str | Path) -> str:
    """A weights file as reports name it: the shipped demo ones by name, any other by its path."""
    resolved = Path(path).resolve()
    if resolved.parent == DEMO_DIR and resolved.name in DEMO_FILES.values():
        return f"the shipped demo weights ({resolved.name}, trained on simulated frames)"
    return str(path)
