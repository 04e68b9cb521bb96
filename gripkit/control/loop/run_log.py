"""Reading a closed-loop tick log (`run-controller --log`) back, refusing what is not one.

The log is written by `gripkit.control.loop.ticklog` one flushed line a record, so a killed run leaves a log
that simply stops: possibly mid-line, and without its "end" or "error" record. Plotting such a log as if the
run had finished would hide that it did not, so it is refused by name unless the caller asks for the part
that is there (`partial`). Anything else (another JSON-lines file, a tick without its openings) is one line
naming the file and the line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripkit.control.loop.ticklog import PER_AGENT_KEYS, TICK_KEYS, RecordType
from gripkit.errors import UsageError

MAX_LOG_BYTES = 2 * 1024**3
"""A 10 Hz run logs about 3 kB a tick: 2 GB is several days of ticks, and far more than a figure can show."""


@dataclass(frozen=True)
class RunLog:
    """One run's records, in the order written."""

    path: Path
    start: dict[str, Any]
    ticks: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    last: dict[str, Any] | None = None
    """The "end" or "error" record; None for a partial log read with `partial=True`."""

    @property
    def agents(self) -> int:
        return len(self.ticks[0]["openings_mm"])

    @property
    def outcome(self) -> str:
        """How the run ended, in the log's own words."""
        if self.last is None:
            return "log ends without an end record (run killed?)"
        if self.last["type"] == RecordType.ERROR:
            return f"stopped: {self.last.get('message', '')}"
        verdict = self.last.get("verdict")
        if isinstance(verdict, dict) and verdict.get("outcome"):  # the simulated world's, as evaluate judges
            return f"{verdict['outcome']} (the simulated world's verdict)"
        result = self.last.get("result") or {}
        return str(result.get("ending") or result.get("outcome") or "ended")


def read_run_log(path: Path, *, partial: bool = False) -> RunLog:
    """Parse a tick log; `UsageError` for a file that is not one, or that was cut short (unless `partial`)."""
    path = Path(path)
    lines = _lines(path)
    start = _record(path, lines, 0) if lines else None
    if not isinstance(start, dict) or start.get("type") != RecordType.START:
        raise UsageError(
            f"{path} is not a gripkit tick log (its first line is not a \"start\" record; "
            "a controller run writes one as a tick log)", settings=("a tick log",)
        )
    log = RunLog(path, start)
    for number in range(1, len(lines)):
        record = _record(path, lines, number, partial=partial)
        if record is None:  # a cut-off last line of a partial log
            break
        kind = record.get("type")
        if log.last is not None:
            raise UsageError(f"{path} line {number + 1}: a {kind!r} record after the run's {log.last['type']!r} record")
        if kind == RecordType.TICK:
            _check_tick(path, number, record, log)
            log.ticks.append(record)
        elif kind == RecordType.EVENT:
            log.events.append(record)
        elif kind in (RecordType.END, RecordType.ERROR):
            object.__setattr__(log, "last", record)
        else:
            raise UsageError(f"{path} line {number + 1}: unknown record type {kind!r} (expected one of "
                             f"{', '.join(t for t in RecordType if t is not RecordType.START)})")
    if not log.ticks:
        raise UsageError(f"{path} has no tick records: the run stopped before its first tick ({log.outcome})")
    if log.last is None and not partial:
        raise UsageError(
            f"{path} is truncated: it stops after tick {log.ticks[-1]['tick']} without an \"end\" or \"error\" "
            "record (the run was killed?); ask for a partial plot to plot what is there", settings=("a partial plot",)
        )
    return log


def _lines(path: Path) -> list[str]:
    try:
        size = path.stat().st_size
        if size > MAX_LOG_BYTES:
            raise UsageError(f"{path} is {size / 1024**3:.1f} GB: larger than any tick log gripkit plots (2 GB)")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"tick log {path} does not exist") from None
    except IsADirectoryError:
        raise UsageError(f"tick log {path} is a folder, not a file") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path} is not a gripkit tick log (not UTF-8 text)") from None
    except OSError as exc:
        raise UsageError(f"tick log {path} cannot be read: {exc.strerror or exc}") from None
    return text.splitlines()


def _record(path: Path, lines: list[str], number: int, *, partial: bool = False) -> dict[str, Any] | None:
    last = number == len(lines) - 1
    try:
        record = json.loads(lines[number])
    except ValueError:
        if number == 0:
            return None
        if last and partial:
            return None
        if last:
            raise UsageError(
                f"{path} is truncated: its last line ({number + 1}) is cut off (the run was killed while writing?); "
                "ask for a partial plot to plot what is there", settings=("a partial plot",)
            ) from None
        raise UsageError(f"{path} line {number + 1} is not JSON: not a gripkit tick log") from None
    if not isinstance(record, dict):
        raise UsageError(f"{path} line {number + 1} is not a JSON object: not a gripkit tick log")
    return record


def _check_tick(path: Path, number: int, record: dict[str, Any], log: RunLog) -> None:
    missing = [key for key in TICK_KEYS if key not in record]
    if missing:
        raise UsageError(f"{path} line {number + 1}: tick record without {', '.join(missing)}")
    agents = len(log.ticks[0]["openings_mm"]) if log.ticks else None
    for key in PER_AGENT_KEYS:
        value = record[key]
        if not isinstance(value, list) or not value or (agents is not None and len(value) != agents):
            want = f"{agents} value(s)" if agents else "one value per agent"
            raise UsageError(f"{path} line {number + 1}: tick {key} must be a list of {want}")
    if not isinstance(record["start_s"], int | float):
        raise UsageError(f"{path} line {number + 1}: tick start_s must be a number")
