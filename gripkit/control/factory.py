"""Every controller is built here, by its kind: `make_controller` (one controller, given what it needs now) and
`controller_for` (what the closed loop is handed: a learned controller, or a baseline's factory that waits for
the no-contact references). `gripkit run-controller`, `gripkit evaluate` and `gripkit replay` all build theirs
here."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from gripkit.control.baselines import ContactAreaMPC, ContactAreaPD
from gripkit.control.defaults import BASELINE_RATE_HZ, ControllerKind
from gripkit.control.encoder import TactileEncoder
from gripkit.control.learned import LearnedMPCController
from gripkit.control.mpc.controller import TactileMPC
from gripkit.control.opening import OpeningController
from gripkit.drivers.base import GripperLimits
from gripkit.errors import ConfigError

if TYPE_CHECKING:
    from gripkit.control.bundle.contents import WeightsBundle
    from gripkit.control.loop.step import ControllerFactory

UNSPECIFIED_DT_S = 0.1
"""A baseline built with neither a period nor weights runs at the learned controllers' 10 Hz."""


def make_controller(
    kind: ControllerKind,
    *,
    weights: WeightsBundle | None = None,
    references: Sequence[np.ndarray] | None = None,
    limits: Sequence[GripperLimits] | None = None,
    dt_s: float | None = None,
    grippers: int = 2,
    encoder_threads: int = 1,
    bounded: bool = True,
) -> OpeningController:
    """Build a controller of `kind`: a learned one needs `weights` of that kind and runs at their dt (another
    `dt_s` is refused; `bounded=False` plans unconstrained, as training fits); a baseline needs one no-contact
    `references` frame per sensor and runs at `dt_s` (default: the weights' dt, else `UNSPECIFIED_DT_S`)."""
    if kind.learned:
        if weights is None:
            raise ConfigError(f"controller {kind.value!r} needs a weights file", settings=("a weights file",))
        if weights.kind != kind:
            raise ConfigError(f"controller {kind.value!r} needs {kind} weights, but {weights.source} holds "
                              f"{weights.kind}")
        if dt_s is not None and abs(dt_s - weights.dt) > 1e-9:
            raise ConfigError(
                f"{weights.source} was made for a control period of {weights.dt:g} s; "
                f"run the loop at {1 / weights.dt:g} Hz, not {1 / dt_s:g} Hz"
            )
        mpc = TactileMPC(weights)
        encoder = TactileEncoder.from_bundle(weights, threads=encoder_threads)
        return LearnedMPCController(encoder, mpc, grippers=grippers, limits=limits, bounded=bounded)
    if references is None:
        raise ConfigError(f"controller {kind.value!r} needs each sensor's no-contact reference frame")
    period = dt_s if dt_s is not None else (weights.dt if weights is not None else UNSPECIFIED_DT_S)
    cls = ContactAreaPD if kind is ControllerKind.PD else ContactAreaMPC
    return cls(references, dt_s=period, limits=limits)


def controller_for(
    kind: ControllerKind,
    *,
    weights: WeightsBundle | None,
    limits: Sequence[GripperLimits],
    rate_hz: float | None = None,
) -> OpeningController | ControllerFactory:
    """What the closed loop runs: a learned controller built now (its MPC bounded by `limits`), or a baseline's
    factory, called with the no-contact references once the loop has taken them. A baseline runs at `rate_hz`,
    else at the weights' rate if any were given, else at `BASELINE_RATE_HZ`; a learned one at its weights'."""
    if kind.learned:
        return make_controller(kind, weights=weights, limits=limits)
    if rate_hz is None:
        rate_hz = 1.0 / weights.dt if weights is not None else BASELINE_RATE_HZ
    period_s = 1.0 / rate_hz

    def factory(references: Sequence[np.ndarray]) -> OpeningController:
        return make_controller(kind, references=references, limits=limits, dt_s=period_s)

    return factory
