"""The MPC's box bounds per agent (acceleration, velocity, opening), from the weights and the grippers' limits."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from gripkit.drivers.base import GripperLimits


@dataclass(frozen=True)
class MPCBounds:
    """Box bounds per agent: |a| ≤ a_max, |v| ≤ v_max and p_min ≤ p ≤ p_max over the horizon (inf = none)."""

    a_max_mm_s2: tuple[float, ...]
    v_max_mm_s: tuple[float, ...]
    p_min_mm: tuple[float, ...]
    p_max_mm: tuple[float, ...]

    @classmethod
    def none(cls, agents: int) -> MPCBounds:
        """No bound at all."""
        inf = (math.inf,) * agents
        return cls(inf, inf, (-math.inf,) * agents, inf)

    @classmethod
    def from_gripper_limits(cls, limits: Sequence[GripperLimits]) -> MPCBounds:
        """The stroke and the sensor's safe minimum as opening bounds, the speed limit as velocity bound."""
        return cls(
            a_max_mm_s2=(math.inf,) * len(limits),
            v_max_mm_s=tuple(lim.max_speed_mm_s for lim in limits),
            p_min_mm=tuple(lim.min_opening_mm for lim in limits),
            p_max_mm=tuple(lim.max_opening_mm for lim in limits),
        )

    def tighten(self, other: MPCBounds) -> MPCBounds:
        """The intersection of two sets of bounds: the tighter value wins, agent by agent."""
        return MPCBounds(
            tuple(map(min, self.a_max_mm_s2, other.a_max_mm_s2)),
            tuple(map(min, self.v_max_mm_s, other.v_max_mm_s)),
            tuple(map(max, self.p_min_mm, other.p_min_mm)),
            tuple(map(min, self.p_max_mm, other.p_max_mm)),
        )

    @property
    def active(self) -> bool:
        """True if any bound is finite (otherwise bounded planning is the closed form)."""
        values = (*self.a_max_mm_s2, *self.v_max_mm_s, *self.p_max_mm, *(-p for p in self.p_min_mm))
        return any(math.isfinite(v) for v in values)
