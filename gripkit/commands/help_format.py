"""`--help` shows an on/off option as a bare flag (`--json`), not as `--json <bool>`.

typer 0.29's rich help prints every option's type, flags included, which reads as if `--json` wanted a
value (`--json true`), and the type column widens every table past 80 columns. Its plain-text help already
leaves flags bare; this makes the rich one agree. It wraps one method of typer's option class, so a typer
without that method (an older or newer release) is left as it is rather than broken.
"""

from __future__ import annotations

from typing import Any


def show_flags_as_flags() -> None:
    from typer import core

    option = getattr(core, "TyperOption", None)
    original = getattr(option, "display_type_rich", None)
    if original is None or getattr(original, "_gripkit_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "count", False):
            return "(repeat)"
        if getattr(self, "is_flag", False):
            return None
        return original(self, ctx)

    display_type_rich._gripkit_flags = True  # type: ignore[attr-defined]
    option.display_type_rich = display_type_rich  # type: ignore[union-attr]
