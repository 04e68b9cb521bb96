"""The emulated Robotiq 2F: finger kinematics, contact and the register state machine, free of any transport.

The emulator (`robotiq_emulator.py`) puts this behind a Modbus slave; the simulated world reads the finger
opening from it and supplies the force whatever sits between the fingers pushes back with (`JawLoad`).
Time comes from the injected clock; the model only moves when someone calls `advance_to` (directly, or
through `registers`, `write_command` and `opening_mm`), so a `SimClock` runs it faster than real time.

Behaviour, following the Robotiq 2F manuals where they are explicit:
- rACT rising starts a timed activation (gSTA 0 -> 1 -> 3) during which the fingers sweep fully open, fully
  closed and open again (the sweep stops at an object rather than passing through it); rACT falling resets
  the gripper and clears latched major faults.
- With rGTO set and activation complete, the fingers travel toward rPR at the rSP speed and follow a new
  rPR live. Closing stops where the load pushes back with the rFR force limit (gOBJ 2, gCU rises with the
  force); reaching the target first gives gOBJ 3; if the load later drops below the limit the fingers go
  on toward the target (object lost -> gOBJ 3). gOBJ is 0 while moving and while rGTO is clear.
- Warnings 0x07 (rGTO without rACT) and 0x05 (rGTO during activation) are reported while they apply.
- Injected major faults latch and stop the fingers until rACT falls and rises; minor ones clear by themselves.
- rATR runs the emergency auto-release: slow travel to the mechanical end given by rARD (0 closing,
  1 opening), fault 0x0B meanwhile, then 0x0F latched.
- A `JawLoad` can only push the fingers open, so contact while opening (gOBJ 1) never happens here.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

from gripkit.clock import Clock, RealClock
from gripkit.drivers.robotiq.bus import DEFAULT_MODEL
from gripkit.drivers.robotiq.codec import (
    GOBJ_AT_TARGET,
    GOBJ_CONTACT_CLOSING,
    GOBJ_MOVING,
    GSTA_ACTIVATING,
    GSTA_ACTIVE,
    GSTA_RESET,
    Calibration,
    Command,
    Status,
    counts_to_opening_mm,
    decode_command,
    encode_status,
    is_major_fault,
    model_profile,
    rfr_to_force_n,
    rsp_to_speed_mm_s,
)
from gripkit.sim.settings import STIFFNESS

MAX_STEP_S = 0.002
"""Longest integration step while the fingers move (0.3 mm at full 2F-85 speed)."""

MOVING_CURRENT_MA = 160.0
"""Motor current while travelling freely (the manual's example frame shows gCU 0x10 while moving)."""

HOLDING_BASE_MA = 100.0
HOLDING_MA_PER_N = 2.5
"""Holding an object draws HOLDING_BASE_MA plus this per newton of grip force (about 690 mA at 235 N)."""

_CLEAR_AFTER_S = 1.0


class JawLoad(Protocol):
    """Whatever is between the fingers: the force (N, >= 0) it pushes back with at an opening.

    0 when not touching. Called with the model's lock held: it must not wait for a thread that is itself
    calling into the same model.
    """

    def force_n(self, opening_mm: float) -> float: ...


@dataclass(frozen=True)
class ElasticObject:
    """An object of a given width that pushes back linearly once the fingers close past it."""

    width_mm: float
    stiffness_n_per_mm: float = STIFFNESS.default

    def force_n(self, opening_mm: float) -> float:
        return max(0.0, (self.width_mm - opening_mm) * self.stiffness_n_per_mm)


class GripperModel:
    """One emulated 2F gripper; thread-safe, monotonic in time."""

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        clock: Clock | None = None,
        load: JawLoad | None = None,
        activation_s: float = 1.0,
        counts_open: int = 3,
        counts_closed: int = 230,
    ) -> None:
        self.profile = model_profile(model)
        self.model = self.profile.model
        self.clock: Clock = clock if clock is not None else RealClock()
        self.load = load
        self.activation_s = float(activation_s)
        self.calibration = Calibration(counts_open, counts_closed)
        self._lock = threading.RLock()
        self._t = self.clock.now()
        self._command = Command()
        self._pos = float(counts_open)
        self._active = False  # rACT seen high since the last reset
        self._sta = GSTA_RESET
        self._activation_start_s = 0.0
        self._activation_from = self._pos
        self._obj = GOBJ_MOVING
        self._contact_force_n = 0.0
        self._moving = False
        self._latched_fault = 0
        self._soft_fault = 0
        self._soft_fault_until_s = 0.0
        self._releasing = False

    # ------------------------------------------------------------------ public interface
    def advance_to(self, t: float) -> None:
        """Integrate the fingers up to time `t`; earlier times are ignored (time never runs backwards)."""
        with self._lock:
            while self._t < t:
                self._t = self._step(t)
            if self._soft_fault and self._t >= self._soft_fault_until_s:
                self._soft_fault = 0

    def write_command(self, registers: list[int]) -> None:
        """Apply a command block (registers from 1000 on, at least three) at the clock's current time."""
        command = decode_command(registers)
        with self._lock:
            self.advance_to(self.clock.now())
            previous, self._command = self._command, command
            if not command.rACT:
                self._reset()
            elif not previous.rACT:
                self._start_activation()
            if command.rATR and not previous.rATR and self._active and not self._latched_fault:
                self._releasing = True
                self._sta = GSTA_RESET
            self._step(
                self._t
            )  # settle gOBJ for the new command at once: the echo must not come with a stale gOBJ

    def command(self) -> Command:
        """The last command block written."""
        with self._lock:
            return self._command

    def status(self) -> Status:
        """The status block now, as fields."""
        with self._lock:
            self.advance_to(self.clock.now())
            going = bool(self._command.rGTO and self._sta == GSTA_ACTIVE and not self._latched_fault)
            return Status(
                gACT=int(self._active),
                gGTO=int(going),
                gSTA=self._sta,
                gOBJ=self._obj if going else GOBJ_MOVING,
                gFLT=self._fault_code(),
                gPR=self._command.rPR,
                gPO=min(255, max(0, round(self._pos))),
                gCU=min(255, round(self._current_ma() / 10.0)),
            )

    def registers(self) -> list[int]:
        """The three status registers (2000-2002) now."""
        return encode_status(self.status())

    def opening_mm(self, t: float | None = None) -> float:
        """The finger opening at time `t` (default now); a time already passed reads the current opening."""
        with self._lock:
            self.advance_to(self.clock.now() if t is None else t)
            return counts_to_opening_mm(self._pos, self.calibration, self.profile.stroke_mm)

    def raise_fault(self, code: int, clear_after_s: float = _CLEAR_AFTER_S) -> None:
        """Make the gripper report gFLT `code`: major codes latch until rACT falls and rises (and stop the
        fingers), others clear by themselves after `clear_after_s`."""
        if not 0 < code <= 0x0F:
            raise ValueError(f"gFLT codes are 1..15, got {code}")
        with self._lock:
            self.advance_to(self.clock.now())
            if is_major_fault(code):
                self._latched_fault = code
                self._moving = False
            else:
                self._soft_fault = code
                self._soft_fault_until_s = self._t + clear_after_s

    # ------------------------------------------------------------------ state machine
    def _reset(self) -> None:
        self._active = False
        self._sta = GSTA_RESET
        self._latched_fault = 0
        self._releasing = False
        self._moving = False
        self._obj = GOBJ_MOVING
        self._contact_force_n = 0.0

    def _start_activation(self) -> None:
        if self._latched_fault:
            return
        self._active = True
        self._sta = GSTA_ACTIVATING
        self._activation_start_s = self._t
        self._activation_from = self._pos
        self._obj = GOBJ_MOVING

    def _fault_code(self) -> int:
        if self._latched_fault:
            return self._latched_fault
        if self._releasing:
            return 0x0B
        if self._soft_fault:
            return self._soft_fault
        if self._command.rGTO and not self._command.rACT:
            return 0x07
        if self._command.rGTO and self._sta == GSTA_ACTIVATING:
            return 0x05
        return 0

    def _current_ma(self) -> float:
        if self._contact_force_n > 0:
            return HOLDING_BASE_MA + self._contact_force_n * HOLDING_MA_PER_N
        return MOVING_CURRENT_MA if self._moving else 0.0

    def _force_limit_n(self) -> float:
        return rfr_to_force_n(self._command.rFR, self.profile)

    def _counts_per_s(self, speed_mm_s: float) -> float:
        span = self.calibration.counts_closed - self.calibration.counts_open
        return speed_mm_s * span / self.profile.stroke_mm

    def _load_n(self, pos: float) -> float:
        if self.load is None:
            return 0.0
        opening = counts_to_opening_mm(pos, self.calibration, self.profile.stroke_mm)
        return max(0.0, float(self.load.force_n(opening)))

    def _close_toward(self, target: float, force_limit_n: float) -> bool:
        """Move the fingers closed toward `target` unless the load stops them first; True on contact."""
        if self._load_n(target) < force_limit_n:
            self._pos = target
            return False
        lo, hi = self._pos, target  # force below the limit at lo (or already at it), at or above at hi
        if self._load_n(lo) >= force_limit_n:
            return True
        for _ in range(30):
            mid = (lo + hi) / 2
            if self._load_n(mid) >= force_limit_n:
                hi = mid
            else:
                lo = mid
        self._pos = hi
        return True

    def _step(self, t: float) -> float:
        """Advance by one step toward `t`; return the new time."""
        if self._latched_fault or not self._active:
            return t
        if self._sta == GSTA_ACTIVATING:
            return self._step_activation(t)
        if self._releasing:
            return self._step_release(t)
        if not self._command.rGTO:
            self._moving = False
            self._contact_force_n = 0.0
            return t
        return self._step_motion(t)

    def _step_activation(self, t: float) -> float:
        end = self._activation_start_s + self.activation_s
        new_t = min(t, self._t + MAX_STEP_S, end)
        self._moving = True
        path = self._sweep_counts(new_t)
        if path > self._pos:
            self._close_toward(path, rfr_to_force_n(0, self.profile))
        else:
            self._pos = path
        if new_t >= end:
            self._sta = GSTA_ACTIVE
            self._moving = False
            self._pos = float(self.calibration.counts_open)
        return new_t

    def _sweep_counts(self, t: float) -> float:
        """Where the activation sweep (start -> open -> closed -> open, in thirds) puts the fingers at `t`."""
        open_, closed = float(self.calibration.counts_open), float(self.calibration.counts_closed)
        phase = 3.0 * (t - self._activation_start_s) / self.activation_s if self.activation_s > 0 else 3.0
        if phase < 1.0:
            return self._activation_from + (open_ - self._activation_from) * phase
        if phase < 2.0:
            return open_ + (closed - open_) * (phase - 1.0)
        return closed + (open_ - closed) * min(phase - 2.0, 1.0)

    def _step_release(self, t: float) -> float:
        closing = self._command.rARD == 0
        end = float(self.calibration.counts_closed if closing else self.calibration.counts_open)
        speed = self._counts_per_s(self.profile.min_speed_mm_s)
        new_t = min(t, self._t + MAX_STEP_S)
        reach = speed * (new_t - self._t)
        self._moving = True
        if closing:
            done = self._close_toward(min(end, self._pos + reach), self._force_limit_n()) or self._pos >= end
        else:
            self._pos = max(end, self._pos - reach)
            done = self._pos <= end
        if done:
            self._releasing = False
            self._moving = False
            self._latched_fault = 0x0F
        return new_t

    def _step_motion(self, t: float) -> float:
        open_, closed = self.calibration.counts_open, self.calibration.counts_closed
        target = float(min(max(self._command.rPR, open_), closed))
        force_limit = self._force_limit_n()
        if self._obj == GOBJ_CONTACT_CLOSING and not self._moving and target > self._pos:
            load = self._load_n(self._pos)
            if load >= force_limit:  # still held: nothing changes until the load or command does
                self._contact_force_n = load
                return t
        if self._pos == target:
            self._obj, self._moving, self._contact_force_n = GOBJ_AT_TARGET, False, 0.0
            return t
        speed = self._counts_per_s(rsp_to_speed_mm_s(self._command.rSP, self.profile))
        new_t = min(t, self._t + MAX_STEP_S)
        reach = speed * (new_t - self._t)
        self._moving, self._obj, self._contact_force_n = True, GOBJ_MOVING, 0.0
        if target > self._pos:
            if self._close_toward(min(target, self._pos + reach), force_limit):
                self._obj, self._moving = GOBJ_CONTACT_CLOSING, False
                self._contact_force_n = self._load_n(self._pos)
                return new_t
        else:
            self._pos = max(target, self._pos - reach)
        if self._pos == target:
            self._obj, self._moving = GOBJ_AT_TARGET, False
        return new_t
