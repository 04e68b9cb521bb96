"""The whole evaluation as JSON: the settings, every run (outcome, reason, times, variation, trace), the cells."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gripkit.evaluate.plan import Settings
from gripkit.evaluate.runs import RunResult
from gripkit.evaluate.table import Summary


def evaluation_json(
    settings: Settings, results: Sequence[RunResult], *, interrupted: bool, planned: int, wall_s: float
) -> dict[str, Any]:
    summary = Summary(results, settings.objects, settings.controllers)
    return {
        "settings": settings.to_json(),
        "planned_runs": planned,
        "finished_runs": len(results),
        "interrupted": interrupted,
        "wall_s": wall_s,
        "cells": summary.to_json(),
        "runs": [r.to_json() for r in results],
    }
