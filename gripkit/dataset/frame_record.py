"""What is recorded with one frame of the sensors: one value per agent (1 for an imported one-sensor dataset,
2 for the bi-manual rig) of every signal, and the JSON form frames.json and the journal hold.

A value a device did not report is NaN (numbers) or None (counters, gOBJ, fault codes), written as null:
an imported dataset has no timestamps, counters, gOBJ or currents, and gripkit never invents them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gripkit.dataset.labels import FramePhase
from gripkit.errors import DataError

_FIELDS = (
    "sensor_timestamps_s", "sensor_counters", "commanded_opening_mm", "measured_opening_mm", "velocity_mm_s",
    "object", "fault", "current_ma", "slip",
)


def frame_file_name(agent: int, opening_mm: float, index: int) -> str:
    """Sensor, that gripper's measured opening (2 decimals), frame index."""
    return f"{agent}_w{opening_mm:.2f}mm_f{index:02d}.png"


@dataclass(frozen=True)
class FrameRecord:
    """Everything recorded with one frame; each tuple holds one value per agent, in the dataset's agent order."""

    index: int
    sensor_timestamps_s: tuple[float, ...]
    sensor_counters: tuple[int | None, ...]
    commanded_opening_mm: tuple[float, ...]
    measured_opening_mm: tuple[float, ...]
    velocity_mm_s: tuple[float, ...]
    object: tuple[str | None, ...]
    fault: tuple[int | None, ...]
    current_ma: tuple[float, ...]
    slip: tuple[bool, ...]
    phase: FramePhase | None = None
    """What the routine was doing (format 3); None in formats 1 and 2, whose frames are all opening steps."""

    @property
    def agents(self) -> int:
        return len(self.measured_opening_mm)

    @property
    def opening_phase(self) -> FramePhase:
        """The phase, an older format's frame counted as an opening step."""
        return FramePhase.OPEN if self.phase is None else self.phase

    @property
    def files(self) -> tuple[str, ...]:
        """The image file of each agent: sensor, measured opening of that gripper, frame index."""
        return tuple(frame_file_name(a, opening, self.index) for a, opening in enumerate(self.measured_opening_mm, 1))

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "files": list(self.files),
            "sensor_timestamps_s": _floats_out(self.sensor_timestamps_s),
            "sensor_counters": [None if c is None else int(c) for c in self.sensor_counters],
            "commanded_opening_mm": _floats_out(self.commanded_opening_mm),
            "measured_opening_mm": _floats_out(self.measured_opening_mm),
            "velocity_mm_s": _floats_out(self.velocity_mm_s),
            "object": [None if o is None else str(o) for o in self.object],
            "fault": [None if f is None else int(f) for f in self.fault],
            "current_ma": _floats_out(self.current_ma),
            "slip": [bool(s) for s in self.slip],
            **({} if self.phase is None else {"phase": self.phase.value}),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FrameRecord:
        """Rebuild a record from frames.json; raises KeyError/TypeError/ValueError on a malformed one."""
        measured = data["measured_opening_mm"]
        if not isinstance(measured, list) or not measured:
            raise ValueError("measured_opening_mm must hold one value per agent")
        agents = len(measured)

        def values(key: str, kind: type, nullable: bool = True) -> tuple[Any, ...]:
            raw = data[key]
            if not isinstance(raw, list) or len(raw) != agents:
                raise ValueError(f"{key} must hold {agents} value(s), one per agent")
            if kind is float:
                return tuple(math.nan if v is None else float(v) for v in raw)
            return tuple(None if v is None and nullable else kind(v) for v in raw)

        return cls(
            index=int(data["index"]),
            sensor_timestamps_s=values("sensor_timestamps_s", float),
            sensor_counters=values("sensor_counters", int),
            commanded_opening_mm=values("commanded_opening_mm", float),
            measured_opening_mm=values("measured_opening_mm", float),
            velocity_mm_s=values("velocity_mm_s", float),
            object=values("object", str),
            fault=values("fault", int),
            current_ma=values("current_ma", float),
            slip=values("slip", bool, nullable=False),
            phase=None if data.get("phase") is None else FramePhase(data["phase"]),
        )

    def check(self, agents: int | None = None) -> None:
        """Refuse a record that could not be written truthfully (mixed arity, unnamed opening)."""
        agents = self.agents if agents is None else agents
        for key in _FIELDS:
            if len(getattr(self, key)) != agents:
                raise DataError(f"frame {self.index}: {key} must hold {_arity(agents)}")
        if not all(math.isfinite(v) for v in self.measured_opening_mm):
            raise DataError(f"frame {self.index}: measured openings must be finite, got {self.measured_opening_mm}")


def _arity(agents: int) -> str:
    if agents == 2:
        return "two values (agent 1, agent 2)"
    return f"{agents} value(s), one per agent"


def _floats_out(values: tuple[float, ...]) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values]
