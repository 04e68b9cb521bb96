"""The loop's side of the controller: building it, its period, and one step that returns targets, plan and the
time spent encoding.

`OpeningController.step` returns targets only; `ControllerStep` is the one place that reads the plan the
controller keeps and times its frames → features stage (by wrapping that stage for the run), so nothing else in
the loop reaches into a controller.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from time import perf_counter
from types import TracebackType
from typing import Any

import numpy as np

from gripkit.control.opening import OpeningController
from gripkit.drivers.base import Rig
from gripkit.errors import UsageError

ControllerFactory = Callable[[Sequence[np.ndarray]], OpeningController]
"""Builds a controller from each sensor's no-contact reference frame (the contact-area baselines need them)."""


def build_controller(
    controller: OpeningController | ControllerFactory, references: Sequence[np.ndarray]
) -> OpeningController:
    """The controller itself (given the references if it takes them), or what the factory builds from them."""
    if isinstance(controller, OpeningController):
        if callable(take := getattr(controller, "take_references", None)):
            take(references)
        return controller
    built = controller(references)
    if not isinstance(built, OpeningController):
        raise UsageError(f"the controller factory returned {type(built).__name__}, not an OpeningController")
    return built


def controller_period_s(controller: OpeningController, rate_hz: float | None) -> float:
    """The controller's period (its dt); a rate asked for must be 1/dt."""
    period_s = float(controller.dt)
    if not (math.isfinite(period_s) and period_s > 0):
        raise UsageError(f"controller {controller.name!r} has no usable period (dt = {controller.dt})")
    if rate_hz is not None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise UsageError(f"the loop rate must be a positive number of Hz, got {rate_hz}")
        if abs(1.0 / rate_hz - period_s) > 1e-9:
            raise UsageError(
                f"controller {controller.name!r} is made for {1 / period_s:g} Hz (dt {period_s:g} s), "
                f"not {rate_hz:g} Hz"
            )
    return period_s


def bound_by_the_rig(controller: OpeningController, rig: Rig) -> None:
    """A learned controller's MPC plans inside the rig's limits (stroke, safe minimum, speed), intersected with
    the weights' own bounds; the loop's clamp still has the last word."""
    mpc = getattr(controller, "mpc", None)
    apply = getattr(mpc, "apply_gripper_limits", None)
    if callable(apply):
        apply([gripper.limits for gripper in rig.grippers])


def bound_near_touch(
    controller: OpeningController, rig: Rig, touch_mm: Sequence[float | None], box_mm: tuple[float, float]
) -> bool:
    """Keep a learned controller's plan within `box_mm` (closing, opening) of each gripper's first-touch opening,
    on top of the rig's limits (`bound_by_the_rig`); True if a box was set. A gripper without a first touch keeps
    its limits."""
    mpc = getattr(controller, "mpc", None)
    if mpc is None or not hasattr(mpc, "bounds") or any(t is None for t in touch_mm):
        return False
    from gripkit.control.mpc.bounds import MPCBounds

    limits = [gripper.limits for gripper in rig.grippers]
    low = tuple(max(lim.min_opening_mm, float(t) - box_mm[0]) for lim, t in zip(limits, touch_mm, strict=True))
    high = tuple(min(lim.max_opening_mm, float(t) + box_mm[1]) for lim, t in zip(limits, touch_mm, strict=True))
    inf = (math.inf,) * len(limits)
    box = MPCBounds(inf, inf, low, high)
    agents = getattr(mpc, "agents", len(limits))
    if agents == 1:  # a single-agent MPC planning each gripper in turn: the box of both together
        box = MPCBounds((math.inf,), (math.inf,), (min(low),), (max(high),))
    mpc.bounds = mpc.bounds.tighten(box)
    return True


@dataclass(frozen=True)
class StepOutput:
    """One controller step: a target opening per gripper, the plan behind them, and the encode time."""

    targets_mm: np.ndarray
    plan_mm: np.ndarray | None
    """Predicted openings (grippers, N), None for a controller without a plan (PD)."""
    encode_s: float
    """Wall time of the frames → features stage (the learned encoder, or the baselines' contact areas)."""


class ControllerStep:
    """Steps a controller and times its frames → features stage: the learned encoder's `encode`/`encode_batch`
    or the baselines' `contact_areas`, wrapped on entering and unwrapped on leaving (the controller is left as
    it was)."""

    def __init__(self, controller: OpeningController, *, wall: Callable[[], float] = perf_counter) -> None:
        self.controller = controller
        self._wall = wall
        self._encode_s = 0.0
        self._wrapped: list[tuple[Any, str]] = []

    def __enter__(self) -> ControllerStep:
        encoder = getattr(self.controller, "encoder", None)
        if encoder is not None:
            owners = [(encoder, "encode"), (encoder, "encode_batch")]
        else:
            owners = [(self.controller, "contact_areas")]
        for owner, name in owners:
            call = getattr(owner, name, None)
            if callable(call) and hasattr(owner, "__dict__") and name not in vars(owner):
                setattr(owner, name, self._timed(call))
                self._wrapped.append((owner, name))
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        for owner, name in self._wrapped:
            delattr(owner, name)
        self._wrapped.clear()

    def __call__(
        self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray
    ) -> StepOutput:
        controller = self.controller
        self._encode_s = 0.0
        targets = np.asarray(controller.step(frames, openings_mm.copy(), velocities_mm_s.copy()), float)
        return StepOutput(targets, controller.last_plan_mm, self._encode_s)

    def _timed(self, call: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = self._wall()
            try:
                return call(*args, **kwargs)
            finally:
                self._encode_s += self._wall() - start

        return timed

