"""Strict JSON from gripkit's numbers: NaN and inf become null (every file and --json is written with
allow_nan=False, which a metric over no rows or a never-reached time would otherwise break)."""

from __future__ import annotations

import math
from typing import Any


def finite_or_null(value: Any) -> Any:
    """`value` with every non-finite float in it, however nested in dicts, lists and tuples, as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: finite_or_null(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_null(item) for item in value]
    return value
