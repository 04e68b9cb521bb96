"""The tick log: one JSON object a line (a "start" header, "tick" records, "event"s, then "end" or "error").

`gripkit replay`, `gripkit evaluate`, the tests and the README read this format: every record type and key is
written here and nowhere else.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import IO, Any

import numpy as np

from gripkit.control.loop.phases import Phase
from gripkit.control.loop.settings import LoopSettings
from gripkit.drivers.base import GripperStatus, TactileFrame
from gripkit.errors import DataError, UsageError
from gripkit.files.jsonsafe import finite_or_null


class RecordType(StrEnum):
    """The "type" of a record, in the order a log holds them: one start, ticks and events, one end or error."""

    START = "start"
    TICK = "tick"
    EVENT = "event"
    END = "end"
    ERROR = "error"


@dataclass(frozen=True)
class TickRecord:
    """One tick as logged and passed to `on_tick`; per-agent lists are in agent order."""

    tick: int
    phase: Phase
    planned_s: float
    start_s: float
    latency_ms: dict[str, float]
    frames: list[dict[str, Any]]
    openings_mm: list[float]
    """The openings fed to the controller (last tick's commands); in the approach, the ones last reported."""
    velocities_mm_s: list[float]
    """Of the commands; in the approach, the ramp's (−approach speed, 0 once a gripper has stopped)."""
    plan_mm: list[list[float]] | None
    targets_mm: list[float | None]
    """What the controller (in the approach: the ramp) asked for, before clamping."""
    commands_mm: list[float | None]
    """The clamped openings sent with `move()`; None for a gripper stopped at first contact in the approach."""
    speeds_mm_s: list[float | None]
    status: list[dict[str, Any]]
    contact_px: list[int]
    contact: list[bool]
    truth: dict[str, Any] | None

    def to_json(self) -> dict[str, Any]:
        return {"type": RecordType.TICK.value, **asdict(self)}


TICK_KEYS = tuple(f.name for f in fields(TickRecord))
"""Every key of a tick record besides "type", in the order written."""
PER_AGENT_KEYS = ("openings_mm", "velocities_mm_s", "targets_mm", "commands_mm", "speeds_mm_s", "status",
                  "contact_px", "contact")
"""The tick keys holding one value per agent, in agent order."""


def status_json(status: GripperStatus) -> dict[str, Any]:
    return {
        "opening_mm": status.opening_mm,
        "requested_opening_mm": status.requested_opening_mm,
        "object": status.object.value,
        "fault": status.fault,
        "fault_text": status.fault_text,
        "current_ma": status.current_ma,
    }


def frame_json(frame: TactileFrame) -> dict[str, Any]:
    return {"serial": frame.serial, "timestamp_s": frame.timestamp_s, "counter": frame.counter}


def start_json(
    settings: LoopSettings,
    *,
    controller: str,
    period_s: float,
    start_width_mm: tuple[float, float],
    start_openings_mm: list[float],
    overrun_margin_s: float,
    approach_period_s: float,
    approach_margin_s: float,
    rig: dict[str, Any],
    clock_start_s: float,
) -> dict[str, Any]:
    """The first record: what the run was asked to do, on which rig, from where."""
    approaching = settings.approaching
    return {
        "type": RecordType.START.value,
        "controller": controller,
        "rate_hz": 1.0 / period_s,
        "period_s": period_s,
        "start_width_mm": list(start_width_mm),
        "start_openings_mm": start_openings_mm,
        "hold_s": settings.duration_s,
        "grasp_timeout_s": settings.grasp_timeout_s,
        "overrun_margin_s": overrun_margin_s,
        "force_pct": settings.force_pct,
        "approach_speed_mm_s": settings.approach_speed_mm_s,
        "approach_rate_hz": 1.0 / approach_period_s if approaching else None,
        "approach_overrun_margin_s": approach_margin_s if approaching else None,
        "criteria": asdict(settings.criteria),
        "rig": rig,
        "clock_start_s": clock_start_s,
    }


def plan_json(plan: np.ndarray | None) -> list[list[float]] | None:
    if plan is None:
        return None
    return np.asarray(plan, dtype=float).reshape(len(plan), -1).tolist()


def event_json(event: str, tick: int, **fields: Any) -> dict[str, Any]:
    """An event of the run: first_contact, approach_done, approach_failed, stable_grasp."""
    return {"type": RecordType.EVENT.value, "event": event, "tick": tick, **fields}


def error_json(tick: int, phase: Phase, message: str) -> dict[str, Any]:
    """The last record of a run stopped by a fault or Ctrl-C."""
    return {"type": RecordType.ERROR.value, "tick": tick, "phase": phase, "message": message}


def end_json(result: dict[str, Any], verdict: dict[str, Any] | None = None) -> dict[str, Any]:
    """The last record of a run that ended normally: its result (`LoopResult.to_json`) and, on the simulated rig,
    the world's verdict (`gripkit.evaluate.runs`: what success means there)."""
    record: dict[str, Any] = {"type": RecordType.END.value, "result": result}
    if verdict is not None:
        record["verdict"] = verdict
    return record


class TickLog:
    """JSON lines, one flushed write per record, so a killed run keeps everything up to its last tick.

    `target` is a path (opened here, closed by `close`), an open text stream (left open), or None (no log).
    """

    def __init__(self, target: str | Path | IO[str] | None) -> None:
        self.path: str | None = None
        self._owned = False
        self._failed = False
        self._handle: IO[str] | None = None
        if isinstance(target, str | Path):
            self.path = str(target)
            try:
                self._handle = open(target, "w", encoding="utf-8")  # noqa: SIM115 - closed by close()
            except OSError as exc:
                raise UsageError(f"cannot write the control log {target}: {exc.strerror or exc}") from exc
            self._owned = True
        elif target is not None:
            self._handle = target

    def write(self, record: dict[str, Any]) -> None:
        if self._handle is None:
            return
        try:
            line = json.dumps(record, allow_nan=False, separators=(",", ":"))
        except ValueError:  # a non-finite number (a misbehaving plan): log it as null
            line = json.dumps(finite_or_null(record), allow_nan=False, separators=(",", ":"))
        try:
            self._handle.write(line + "\n")
            self._handle.flush()
        except OSError as exc:
            self._failed = True
            raise self._error(exc) from exc

    def write_quietly(self, record: dict[str, Any]) -> None:
        """Best effort while already failing: the first error is the one to report."""
        try:
            self.write(record)
        except (DataError, ValueError):
            pass

    def close(self) -> None:
        handle, self._handle = self._handle, None
        if handle is None or not self._owned:
            return
        try:
            handle.close()
        except OSError as exc:  # the last buffered lines; after a failed write that error is the one reported
            if not self._failed:
                raise self._error(exc) from exc

    def _error(self, exc: OSError) -> DataError:
        return DataError(f"cannot write the control log {self.path or self._handle}: {exc.strerror or exc}")
