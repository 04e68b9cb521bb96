"""The simulated physical world: two grippers holding one object at two points along it.

Each gripper squeezes the object between a GelSight gel and its other finger. The grip mechanics are springs
in series: the finger-level stiffness of the gel and the object's bulk stiffness give the normal force at a
closure (object width minus finger opening), so a soft object needs a deep squeeze for a given force. What
that force leaves on the gel comes from elastic contact of the two surfaces (`gripkit.sim.grip` and
`gripkit.sim.contact`), so an object softer than the gel leaves a wider, fainter imprint (the paper's stated
limitation). The object's weight is shared by the lever rule.

Friction has a static and a kinetic coefficient. While a grip carries its tangential load Q below its static
capacity (two faces, 2·μs·N) it sticks, yet only in part: Cattaneo–Mindlin, the contact's centre sticks and an
annulus at its edge slips, the stick zone shrinking as Q nears the capacity (c/a = √(1 − Q/2μsN) for the line
and band contacts of cylinders and blocks, ∛ for a bag's point contact; Johnson, *Contact Mechanics*, 1985,
§7.1–7.2). That partial slip is what the sensor sees before anything slides. When Q exceeds the static capacity
the whole contact slides (gross slip) and carries only its kinetic capacity 2·μk·N, until the load falls to that
again; what a sliding grip cannot carry moves to the other gripper, and when both together cannot carry the
weight the object slides out and drops. Gross slip is a viscous law: the slip speed grows with the load the grip
cannot carry.

The world advances on demand (`state(t)`), reading each gripper's opening through the callable attached to
it, so the emulated grippers, the sensors and the tests all see one consistent, clock-driven history.
"""

from __future__ import annotations

import bisect
import math
import random
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any

from gripkit.clock import Clock
from gripkit.drivers.agents import agent_index
from gripkit.sim.catalog import GelSpec, ObjectSpec, default_gel
from gripkit.sim.grip import ContactModel, lever_shares_n

OpeningFn = Callable[[float], float]
"""A gripper's finger opening (mm) at a time on the world's clock (s)."""

SLIP_SPEED_MM_S = 100.0
"""Slip speed when nothing at all holds the load; a partial shortfall slides proportionally slower."""
SLIP_JITTER = 0.3
"""Spread (lognormal sigma) of the slip speed from step to step: stick-slip, drawn from the world's seed."""
LIFT_AFTER_S = 0.5
"""The rig lifts the object off its support once the grasp could carry its weight for this long (ASSUMED 0.2-2 s:
an arm or a hand lifts after the grasp has closed, not at the instant of first touch; with 0 the object was
lifted mid-approach, at a grip just strong enough, and an offset centre of mass slid it out within 0.4 s)."""
STEP_S = 0.002
MAX_STEPS_PER_ADVANCE = 4000
"""A long jump in time is integrated in at most this many steps (coarser ones) to bound the work."""
HISTORY_S = 0.5
"""How far back `state(t)` answers from its record of past steps: a sensor's frame shows the world at its
exposure, which is up to its delivery latency (tens of ms) before the read that asks for it."""


class SlipState(StrEnum):
    """How one grip holds its tangential load (Cattaneo–Mindlin)."""

    STICK = "stick"
    """No tangential load (the object rests on its support) or no contact: nothing slips."""
    PARTIAL = "partial"
    """The grip carries its load; an annulus at the contact's edge slips (incipient slip), the centre sticks."""
    GROSS = "gross"
    """The whole contact slides: the object moves against this gripper's fingers."""


@dataclass(frozen=True)
class ContactState:
    """One gripper's contact with the object at one instant, as the sensor and the dataset see it."""

    in_contact: bool
    normal_force_n: float
    gel_indentation_mm: float
    """The imprint's depth: the gel surface's deepest indentation (elastic contact)."""
    object_compression_mm: float
    """The object's bulk compression under the force (its stiffness in the grip mechanics)."""
    contact_length_mm: float
    """Extent of the contact patch on the visible gel along the object (image x)."""
    contact_width_mm: float
    """Extent of the contact patch on the visible gel along gravity (image y)."""
    patch_centre_mm: float
    """Height of the patch centre above the fingertip end of the visible pad (the image's bottom row)."""
    imprint_axis_mm: float
    """Height above that end of the imprint's axis, on the pad or not: a cylinder's equator, a block's leading
    (first-touching, top) edge, a bag's patch centre."""
    imprint_half_width_mm: float
    """Half extent of the whole imprint across the contact (along gravity), before the pad clips it."""
    imprint_edge_fraction: float
    """The gel's depth where the patch ends (a cylinder's patch edge, a tilted block's far end of its band) as a
    fraction of the deepest."""
    peak_pressure_mpa: float
    tangential_load_n: float
    friction_capacity_n: float
    """What the grip can carry now: static 2·μs·N while it sticks, kinetic 2·μk·N while it slides."""
    slipping: bool
    """Gross slip (`slip_state` is GROSS): kept as the one flag older readers know."""
    slip_state: SlipState
    load_ratio: float
    """Tangential load over the static capacity 2·μs·N (0: no load; past 1 the contact slides)."""
    stick_fraction: float
    """Cattaneo–Mindlin c/a: the sticking share of the contact's half-width (1: all sticks; 0: gross slip)."""
    slip_mm: float
    """Slip accumulated at this gripper since the object was placed (it slides down, towards the fingertip)."""
    shear_mm: float
    """Elastic shear of the gel surface under the tangential load (saturating; grows towards slip)."""
    damaged: bool
    """This gripper's normal force has exceeded the object's damage force (latched)."""


@dataclass(frozen=True)
class WorldState:
    """The whole world at one instant; `agents[0]` is agent 1."""

    time_s: float
    agents: tuple[ContactState, ContactState]
    held: bool
    """The grippers carry the object's weight (it has been lifted and is not falling)."""
    dropped: bool
    damaged: bool
    object_name: str

    def agent(self, agent: int) -> ContactState:
        return self.agents[agent_index(agent)]

    def to_json(self) -> dict[str, Any]:
        """The whole state as a JSON-ready dict (the closed loop reads the typed `SimulatedRig.ground_truth`)."""
        data = asdict(self)
        data["agents"] = [{"agent": i + 1, **asdict(c)} for i, c in enumerate(self.agents)]
        return data


class _Jaw:
    """What one emulated gripper feels: the object's push back on its fingers at an opening."""

    def __init__(self, world: World, index: int) -> None:
        self._world = world
        self._index = index

    def force_n(self, opening_mm: float) -> float:
        # Lock-free on purpose: the gripper model calls this holding its own lock, while the world calls the
        # gripper's opening function holding the world's lock. It reads only a flag the world replaces whole.
        return self._world._normal_force_n(self._index, opening_mm)


class World:
    """One object held by two grippers, advanced on demand along an injected clock (thread-safe)."""

    def __init__(
        self,
        obj: ObjectSpec | None,
        clock: Clock,
        *,
        grasp_span_mm: float | None = None,
        seed: int = 0,
        gel: GelSpec | None = None,
        lift_after_s: float = LIFT_AFTER_S,
    ) -> None:
        self.object = None if obj is None or obj.is_empty else obj
        self.lift_after_s = float(lift_after_s)
        self.gel = gel or default_gel()
        self._clock = clock
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._openings: list[OpeningFn | None] = [None, None]
        if self.object is not None:
            self._model: ContactModel | None = ContactModel(self.object, self.gel)
            self._shares = lever_shares_n(self.object, grasp_span_mm)
            self._kinetic_mu = self.object.kinetic_mu(self.gel)
        else:
            self._model = None
            self._shares = (0.0, 0.0)
            self._kinetic_mu = 0.0
        self._time_s = clock.now()
        self._history: deque[WorldState] = deque(maxlen=math.ceil(HISTORY_S / STEP_S) + 1)
        self.reset()

    def reset(self) -> None:
        """Put the object back on its support between the fingers: no slip, not lifted, undamaged."""
        with self._lock:
            self._slip_mm = [0.0, 0.0]
            self._released = (False, False)  # slid out of that gripper: replaced whole, read lock-free
            self._lifted = False
            self._carrying_since: float | None = None
            self._dropped = False
            self._sliding = [False, False]
            self._damaged = [False, False]
            self._state = self._compute(self._time_s, self._sample_openings(self._time_s), advance_s=0.0)
            self._history.append(self._state)

    def attach_opening(self, agent: int, opening_fn: OpeningFn) -> None:
        """Read this agent's finger opening (mm) through `opening_fn(t_s)` from now on."""
        with self._lock:
            self._openings[agent_index(agent)] = opening_fn

    def jaw(self, agent: int) -> _Jaw:
        """The load this agent's gripper closes against (the `JawLoad` protocol of the gripper model)."""
        return _Jaw(self, agent_index(agent))

    def state(self, t: float | None = None) -> WorldState:
        """Advance to `t` (default: the clock's now) and return the state. The world never runs backwards: an
        earlier `t` given returns the last step at or before it from the recent past (`HISTORY_S`, else the
        oldest kept), no `t` the latest; a state's `time_s` says when it is."""
        with self._lock:
            target = self._clock.now() if t is None else float(t)
            if target > self._time_s:
                self._advance(target)
                return self._state
            if t is None or target >= self._state.time_s:
                return self._state
            at = bisect.bisect_right(self._history, target, key=lambda state: state.time_s)
            return self._history[max(0, at - 1)]

    def _normal_force_n(self, index: int, opening_mm: float) -> float:
        if self._model is None or self._released[index]:
            return 0.0
        return self._model.force_n(self._model.obj.width_mm - opening_mm)

    def _sample_openings(self, t: float) -> tuple[float, float]:
        first, second = (math.inf if fn is None else float(fn(t)) for fn in self._openings)
        return first, second

    def _advance(self, target: float) -> None:
        steps = max(1, min(MAX_STEPS_PER_ADVANCE, math.ceil((target - self._time_s) / STEP_S - 1e-9)))
        start, span = self._time_s, target - self._time_s
        for k in range(1, steps + 1):
            t = target if k == steps else start + span * k / steps
            self._state = self._compute(t, self._sample_openings(t), advance_s=t - self._time_s)
            self._time_s = t
            self._history.append(self._state)

    def _compute(self, t: float, openings: tuple[float, float], advance_s: float) -> WorldState:
        """One step: forces from the openings, loads by the lever rule and friction, slip, drop, damage."""
        model, obj = self._model, self.object
        if model is None or obj is None:
            empty = _no_contact(0.0, False)
            return WorldState(t, (empty, empty), held=False, dropped=False, damaged=False, object_name="empty")
        forces = [self._normal_force_n(i, openings[i]) for i in range(2)]
        for i in range(2):
            if forces[i] > obj.damage_force_n:
                self._damaged[i] = True
        static = [2 * obj.friction * f for f in forces]
        kinetic = [2 * self._kinetic_mu * f for f in forces]
        weight = obj.weight_n
        if not self._lifted and not self._dropped:
            if sum(static) < weight:
                self._carrying_since = None
            elif self._carrying_since is None:
                self._carrying_since = t
            if self._carrying_since is not None and t - self._carrying_since >= self.lift_after_s - 1e-9:
                self._lifted = True  # the grasp has carried the weight for a while: the rig lifts it off its support
        capacity = [kinetic[i] if self._sliding[i] else static[i] for i in range(2)]
        loads, excess = [0.0, 0.0], [0.0, 0.0]
        if self._lifted and not self._dropped:
            loads, excess = self._share_out(capacity)
            for i in range(2):  # a sticking grip asked for more than it holds starts to slide
                if not self._sliding[i] and excess[i] > 0:
                    self._sliding[i] = True
                    capacity[i] = kinetic[i]
            if any(self._sliding):
                loads, excess = self._share_out(capacity)
            speed_factor = math.exp(self._rng.gauss(0.0, SLIP_JITTER)) if any(excess) else 1.0
            released = list(self._released)
            for i in range(2):
                if forces[i] > 0 and excess[i] > 0:
                    self._slip_mm[i] += SLIP_SPEED_MM_S * excess[i] / weight * speed_factor * advance_s
                    released[i] = self._slip_mm[i] >= model.slide_out_mm()
                elif excess[i] <= 0:
                    self._sliding[i] = False  # the load is back within the kinetic capacity: it sticks again
            self._released = (released[0], released[1])
            if all(self._normal_force_n(i, openings[i]) == 0.0 for i in range(2)):
                self._dropped = True  # nothing touches it any more: it falls
                self._released = (True, True)
        else:
            self._sliding = [False, False]
        agents = (
            self._contact(0, forces[0], loads[0], capacity[0], static[0]),
            self._contact(1, forces[1], loads[1], capacity[1], static[1]),
        )
        held = self._lifted and not self._dropped and sum(capacity) >= weight
        return WorldState(t, agents, held=held, dropped=self._dropped, damaged=any(self._damaged),
                          object_name=obj.name)

    def _share_out(self, capacity: list[float]) -> tuple[list[float], list[float]]:
        """(loads carried, loads each slipping gripper cannot carry) for the lever shares and capacities."""
        s, c = self._shares, capacity
        weight = s[0] + s[1]
        if c[0] >= s[0] and c[1] >= s[1]:
            return [s[0], s[1]], [0.0, 0.0]
        for i, j in ((0, 1), (1, 0)):
            if c[i] < s[i] and c[j] >= weight - c[i]:  # i slips, j takes what i cannot carry
                loads, excess = [0.0, 0.0], [0.0, 0.0]
                loads[i], loads[j] = c[i], weight - c[i]
                excess[i] = s[i] - c[i]
                return loads, excess
        shortfall = weight - c[0] - c[1]  # neither can make up for the other: the object slides in both
        return [c[0], c[1]], [shortfall if c[0] > 0 else 0.0, shortfall if c[1] > 0 else 0.0]

    def _contact(
        self, i: int, force_n: float, load_n: float, capacity_n: float, static_n: float
    ) -> ContactState:
        model = self._model
        assert model is not None
        if force_n <= 0:
            return _no_contact(self._slip_mm[i], self._damaged[i])
        imprint = model.imprint(force_n, self._slip_mm[i])
        length, width, centre, axis = model.patch_mm(imprint, self._slip_mm[i])
        sliding = self._sliding[i]
        ratio = load_n / static_n if static_n > 0 else 0.0
        if sliding:
            state, stick = SlipState.GROSS, 0.0
        elif load_n > 0:
            state, stick = SlipState.PARTIAL, model.stick_fraction(ratio)
        else:
            state, stick = SlipState.STICK, 1.0
        return ContactState(
            in_contact=True,
            normal_force_n=force_n,
            gel_indentation_mm=imprint.gel_depth_mm,
            object_compression_mm=model.compression_mm(force_n),
            contact_length_mm=length,
            contact_width_mm=width,
            patch_centre_mm=centre,
            imprint_axis_mm=axis,
            imprint_half_width_mm=imprint.half_width_mm,
            imprint_edge_fraction=imprint.edge_depth_fraction,
            peak_pressure_mpa=imprint.peak_pressure_mpa,
            tangential_load_n=load_n,
            friction_capacity_n=capacity_n,
            slipping=sliding,
            slip_state=state,
            load_ratio=ratio,
            stick_fraction=stick,
            slip_mm=self._slip_mm[i],
            shear_mm=model.shear_mm(load_n, static_n),
            damaged=self._damaged[i],
        )

    def holds(self, agent: int) -> bool:
        """This agent's grip carries its load without sliding (gross slip): the truth the simulated rig's slip
        probe reads, so collection records the widest opening that still holds
        (`gripkit.rig.assembly.slip_probe_of`)."""
        state = self.state().agent(agent)
        return state.in_contact and state.slip_state is not SlipState.GROSS


def _no_contact(slip_mm: float, damaged: bool) -> ContactState:
    return ContactState(
        in_contact=False, normal_force_n=0.0, gel_indentation_mm=0.0, object_compression_mm=0.0,
        contact_length_mm=0.0, contact_width_mm=0.0, patch_centre_mm=0.0, imprint_axis_mm=0.0,
        imprint_half_width_mm=0.0, imprint_edge_fraction=1.0, peak_pressure_mpa=0.0, tangential_load_n=0.0,
        friction_capacity_n=0.0, slipping=False, slip_state=SlipState.STICK, load_ratio=0.0, stick_fraction=1.0,
        slip_mm=slip_mm, shear_mm=0.0, damaged=damaged,
    )
