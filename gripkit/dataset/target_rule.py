"""The names and numbers of the target rule that the command line is built from, importing nothing heavy:
`gripkit train`'s options state them without loading numpy (`gripkit --help` stays fast). The rule itself
is `labels.py`'s, which reads these from here."""

from __future__ import annotations

from enum import StrEnum

DEFAULT_MARGIN_COUNTS = 2.0
"""The default margin inside S, in gripper counts, chosen from closed-loop evaluation (docs/targets.md)."""
MAX_MARGIN_COUNTS = 10.0


class TargetRule(StrEnum):
    """What a frame's terminal target is."""

    MARGIN = "margin"
    """S minus a margin of gripper counts: inside the holding region (the default)."""
    PAPER = "paper"
    """S itself, as the paper labels (a plan that reaches it stops holding)."""
