"""The device interfaces everything above the drivers sees: `Gripper`, `TactileSensor` and a two-agent `Rig`.

The real Robotiq and GelSight drivers and the simulated rig implement these; collection, control and
replay receive a `Rig` and never know which one they have.
"""

from __future__ import annotations

import math
import signal
import threading
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from gripkit.clock import Clock
from gripkit.closing import ClosedOnExit
from gripkit.errors import GripperFault, LimitError


class ObjectState(StrEnum):
    """What the gripper reports about its fingers (Robotiq gOBJ)."""

    MOVING = "moving"
    CONTACT_OPENING = "contact_opening"
    CONTACT_CLOSING = "contact_closing"
    AT_TARGET = "at_target"


class SafeState(StrEnum):
    """Where a gripper goes on Ctrl-C or a fault: keep its grip, or open to its maximum opening."""

    HOLD = "hold"
    OPEN = "open"


@dataclass(frozen=True)
class GripperLimits:
    """The envelope no command may leave, whatever a protocol or weights file asks for.

    `min_opening_mm` is the sensor's safe minimum: closing further would press the two GelSight gels (or
    the gel and the opposite finger) together.
    """

    min_opening_mm: float
    max_opening_mm: float
    max_speed_mm_s: float
    max_force_pct: float

    def __post_init__(self) -> None:
        values = (self.min_opening_mm, self.max_opening_mm, self.max_speed_mm_s, self.max_force_pct)
        if not all(math.isfinite(v) for v in values):
            raise LimitError(f"gripper limits must be finite numbers, got {self}")
        if not 0 <= self.min_opening_mm < self.max_opening_mm:
            raise LimitError(
                f"gripper limits need 0 <= min_opening_mm < max_opening_mm, got "
                f"{self.min_opening_mm} and {self.max_opening_mm}"
            )
        if self.max_speed_mm_s <= 0 or not 0 < self.max_force_pct <= 100:
            raise LimitError(
                f"gripper limits need max_speed_mm_s > 0 and 0 < max_force_pct <= 100, got "
                f"{self.max_speed_mm_s} and {self.max_force_pct}"
            )

    def check(self, opening_mm: float, speed_mm_s: float, force_pct: float) -> None:
        """Raise `LimitError` naming the first value outside the envelope."""
        if not (math.isfinite(opening_mm) and self.min_opening_mm <= opening_mm <= self.max_opening_mm):
            raise LimitError(
                f"opening {opening_mm} mm is outside the limits "
                f"{self.min_opening_mm:g}..{self.max_opening_mm:g} mm"
            )
        if not (math.isfinite(speed_mm_s) and 0 < speed_mm_s <= self.max_speed_mm_s):
            raise LimitError(f"speed {speed_mm_s} mm/s is outside the limit 0..{self.max_speed_mm_s:g} mm/s")
        if not (math.isfinite(force_pct) and 0 <= force_pct <= self.max_force_pct):
            raise LimitError(f"force {force_pct} % is outside the limit 0..{self.max_force_pct:g} %")

    def clamp_opening(self, opening_mm: float) -> float:
        """The nearest opening inside the limits (controllers clamp; explicit user requests are checked)."""
        if not math.isfinite(opening_mm):
            raise LimitError(f"opening {opening_mm} is not a finite number")
        return min(max(opening_mm, self.min_opening_mm), self.max_opening_mm)


@dataclass(frozen=True)
class GripperStatus:
    """One status read in physical units, with the raw counts beside them for the record."""

    timestamp_s: float
    activated: bool
    activating: bool
    going: bool
    object: ObjectState
    opening_mm: float
    requested_opening_mm: float
    position_counts: int
    requested_counts: int
    fault: int
    fault_text: str
    fault_major: bool
    current_ma: float

    def to_json(self) -> dict[str, Any]:
        """The status as a JSON-ready dict; `width_mm` is the opening, named as the CLI documents it."""
        data = asdict(self)
        data["object"] = self.object.value
        data["width_mm"] = self.opening_mm
        return data


class Gripper(ABC):
    """One parallel gripper, commanded in millimetres of finger opening."""

    name: str
    model: str
    serial: str | None
    limits: GripperLimits
    min_speed_mm_s: float = 0.0
    """The slowest speed the hardware moves at (a Robotiq's speed count 0 is its minimum, not zero)."""
    opening_step_mm: float | None = None
    """The opening one position count moves (a 2F-85's ≈ 0.37 mm); None for a gripper commanded continuously."""

    def nearest_opening_mm(self, opening_mm: float) -> float:
        """The opening a command for `opening_mm` actually requests (a whole count of a Robotiq); itself for a
        gripper commanded continuously."""
        return opening_mm

    @abstractmethod
    def activate(self, timeout_s: float = 5.0) -> GripperStatus:
        """Make the gripper ready to move; leave an already active gripper alone."""

    @abstractmethod
    def move(
        self, opening_mm: float, *, speed_mm_s: float | None = None, force_pct: float | None = None
    ) -> GripperStatus:
        """Command an opening and return the status read in the same exchange; do not wait for motion."""

    @abstractmethod
    def wait_motion(self, timeout_s: float = 5.0) -> GripperStatus:
        """Block until the last commanded motion has ended (at target or stopped by contact)."""

    def move_and_wait(
        self,
        opening_mm: float,
        *,
        speed_mm_s: float | None = None,
        force_pct: float | None = None,
        timeout_s: float = 5.0,
    ) -> GripperStatus:
        """Command an opening and block until the motion has ended."""
        self.move(opening_mm, speed_mm_s=speed_mm_s, force_pct=force_pct)
        return self.wait_motion(timeout_s)

    @abstractmethod
    def stop(self) -> GripperStatus:
        """Stop where the fingers are, keeping the grip on any object they hold."""

    @abstractmethod
    def status(self) -> GripperStatus:
        """Read the current status."""

    @abstractmethod
    def close(self) -> None:
        """Release the transport; the gripper keeps its last command."""

    @property
    def where(self) -> str:
        """How a message names this gripper: its connection where the driver knows one, else its name."""
        return self.name

    def describe(self) -> dict[str, Any]:
        """What the dataset and logs record about this gripper."""
        return {"name": self.name, "model": self.model, "serial": self.serial, "limits": asdict(self.limits)}


@dataclass(frozen=True)
class TactileFrame:
    """One RGB image from a tactile sensor, stamped where it was captured."""

    image: np.ndarray
    timestamp_s: float
    counter: int
    serial: str


class TactileSensor(ABC):
    """A tactile camera delivering frames at its own rate; reads return the newest frame, never a backlog."""

    serial: str
    frame_size: tuple[int, int]
    """(width, height) of the delivered RGB frames."""

    @abstractmethod
    def start(self) -> None:
        """Open the device, discard warm-up frames and begin delivering."""

    @abstractmethod
    def read_latest(self, timeout_s: float = 1.0) -> TactileFrame:
        """The newest frame; raise `SensorError` if none arrives within `timeout_s`."""

    @abstractmethod
    def read_next(self, after_counter: int, timeout_s: float = 1.0) -> TactileFrame:
        """The first frame newer than `after_counter`; raise `SensorError` if none arrives in time."""

    @abstractmethod
    def capture_reference(self, frames: int = 10) -> np.ndarray:
        """Average `frames` frames as the no-contact reference (call with nothing touching the gel)."""

    @property
    @abstractmethod
    def reference(self) -> np.ndarray:
        """The no-contact reference frame of this run; raise `SensorError` if none was captured."""

    @property
    @abstractmethod
    def dropped_frames(self) -> int:
        """Frames really lost in this run: failed or undecodable reads, slots the device delivered nothing in.
        Frames overwritten unread between two reads (a latest-frame reader's counter gaps) are not lost."""

    @property
    @abstractmethod
    def duplicate_frames(self) -> int:
        """Reads that returned a frame an earlier read had already returned."""

    @abstractmethod
    def close(self) -> None:
        """Stop delivering and release the device."""

    def describe(self) -> dict[str, Any]:
        """What the dataset and logs record about this sensor."""
        return {"serial": self.serial, "frame_size": list(self.frame_size)}


_HELD_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


@contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold the signals that stop a run while the block runs, then hand the first that came to its own handler
    (Ctrl-C's raises `KeyboardInterrupt`). Python handles signals in the main thread only: elsewhere this
    holds nothing, as nothing could arrive there."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous: dict[int, Any] = {}
    for name in _HELD_SIGNALS:
        number = getattr(signal, name, None)
        if number is not None:
            previous[number] = signal.signal(number, lambda signum, _frame: arrived.append(signum))
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    if arrived:
        handler = previous[arrived[0]]
        if callable(handler):
            handler(arrived[0], None)
        elif handler == signal.SIG_DFL:
            signal.raise_signal(arrived[0])


class SingleGripper:
    """One gripper driven by hand (`gripkit gripper move/open/close`) as what a guarded activity moves: its safe
    state is stopping where it stands (`Gripper.stop`: halt, or keep the grip where the fingers touch)."""

    def __init__(self, gripper: Gripper) -> None:
        self.gripper = gripper
        self.stopped: GripperStatus | None = None

    def go_safe(self) -> list[str]:
        """Stop the fingers (a second stop signal meanwhile waits until the stop is sent); one line if it could
        not be sent."""
        with _interrupts_held():
            try:
                self.stopped = self.gripper.stop()
            except Exception as exc:  # noqa: BLE001 - said in the stop line, whatever it was
                return [f"could not stop the fingers ({' '.join(str(exc).split()) or type(exc).__name__})"]
        return []

    def safe_state_line(self, problems: list[str]) -> str:
        """How `go_safe` left the fingers, for the end of a stop line."""
        if problems or self.stopped is None:
            return "; ".join(problems) or "the fingers were not stopped"
        return f"fingers stopped at {self.stopped.opening_mm:.1f} mm"


@dataclass
class Rig(ClosedOnExit):
    """Two grippers and two sensors in a fixed agent order: index 0 is agent 1, index 1 is agent 2.

    `with rig:` closes it however the block ends; an activity inside has already made the grippers safe
    (`gripkit.guard.guarded`), so closing never moves them."""

    grippers: tuple[Gripper, Gripper]
    sensors: tuple[TactileSensor, TactileSensor]
    clock: Clock
    safe_state: SafeState = SafeState.HOLD
    safe_speed_mm_s: float = 20.0

    def go_safe(self) -> list[str]:
        """Put every gripper in the safe state; return one line per gripper that could not be reached.

        A Ctrl-C (or SIGTERM/SIGHUP) arriving meanwhile, such as a second press after the one that stopped the
        run, is held until both grippers have been sent their safe command and raised as `KeyboardInterrupt`
        then: it must not leave the second gripper where it was.
        """
        with _interrupts_held():
            return self._go_safe()

    def _go_safe(self) -> list[str]:
        problems: list[str] = []
        for gripper in self.grippers:
            try:
                if self.safe_state is SafeState.OPEN:
                    speed = min(max(self.safe_speed_mm_s, gripper.min_speed_mm_s), gripper.limits.max_speed_mm_s)
                    gripper.move(gripper.limits.max_opening_mm, speed_mm_s=speed)
                else:
                    gripper.stop()
            except Exception as exc:  # noqa: BLE001 - every gripper gets its chance, whatever the other did
                problems.append(f"{gripper.name}: could not reach the safe state ({exc})")
        return problems

    def safe_state_line(self, problems: list[str]) -> str:
        """How `go_safe` left the grippers, for the end of a stop line."""
        line = f"grippers put in the '{self.safe_state.value}' safe state"
        return f"{line} except: {'; '.join(problems)}" if problems else line

    def check_speed(self, speed_mm_s: float, what: str) -> None:
        """Refuse (`LimitError`) a speed asked for that a gripper may not or cannot move at: above its limit, or
        below the slowest it moves (a Robotiq's slowest is 20 mm/s). Nothing is clamped: bad input is refused.
        0 passes, for callers that give it a meaning of their own (no approach)."""
        for gripper in self.grippers:
            top, slowest = gripper.limits.max_speed_mm_s, gripper.min_speed_mm_s
            if not (math.isfinite(speed_mm_s) and speed_mm_s <= top):
                raise LimitError(f"{what} {speed_mm_s:g} mm/s is above {gripper.name}'s limit of {top:g} mm/s")
            if 0 < speed_mm_s < slowest:
                raise LimitError(f"{what} {speed_mm_s:g} mm/s is below the {slowest:g} mm/s {gripper.name} moves at "
                                 "the slowest")

    def check_ready(self) -> None:
        """Refuse, before anything is written or moved, a gripper that is not activated or holds a latched fault:
        nothing could move it, and activating it here would sweep the fingers through whatever they hold."""
        for gripper in self.grippers:
            status = gripper.status()
            where = gripper.where
            if status.fault_major:
                raise GripperFault(
                    f"{where}: latched fault 0x{status.fault:02X} ({status.fault_text}); recover by activating it "
                    "with a reset; the fingers sweep: empty the jaws first",
                    status.fault, settings=("activating it with a reset",),
                )
            if not status.activated:
                raise GripperFault(
                    f"{where}: not activated; activate it first; the fingers sweep fully open and closed: empty "
                    "the jaws first",
                    0x07, settings=("activate it",),
                )

    def close(self) -> None:
        """Release every device, sensors first (they hold threads), grippers last."""
        for device in (*self.sensors, *self.grippers):
            try:
                device.close()
            except Exception:  # noqa: BLE001 - closing must reach every device
                pass

    def describe(self) -> dict[str, Any]:
        """The rig as recorded in dataset metadata and controller logs, in agent order (a simulated rig says
        so in "simulated")."""
        return {
            "simulated": False,
            "safe_state": self.safe_state.value,
            "agents": [
                {"agent": i + 1, "gripper": g.describe(), "sensor": s.describe()}
                for i, (g, s) in enumerate(zip(self.grippers, self.sensors, strict=True))
            ],
        }
