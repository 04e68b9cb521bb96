"""The learned MPC behind the common controller interface: the closed loop's controller, and the step replay runs
over a recorded trial."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder import TactileEncoder
from gripkit.control.mpc.controller import MPCPlan, TactileMPC
from gripkit.control.opening import check_limits, clamp_targets, per_gripper
from gripkit.drivers.base import GripperLimits
from gripkit.errors import ConfigError, UsageError


class LearnedMPCController:
    """The learned MPC behind the common interface: encode (one batched call) → plan → first opening.

    A two-agent MPC plans both grippers jointly; a single-agent MPC (LeTac's controller, the paper's
    baseline) plans each gripper on its own as a batch of one-agent problems. Bounds come from the
    weights and, with `limits`, each gripper's stroke, safe minimum and speed.
    """

    def __init__(
        self,
        encoder: TactileEncoder,
        mpc: TactileMPC,
        *,
        grippers: int = 2,
        limits: Sequence[GripperLimits] | None = None,
        bounded: bool = True,
    ) -> None:
        if encoder.embedding_size != mpc.embedding_size:
            raise ConfigError(
                f"the encoder's embedding size {encoder.embedding_size} does not match the MPC's M={mpc.embedding_size}"
            )
        if mpc.agents not in (1, grippers):
            raise ConfigError(f"a {mpc.agents}-agent MPC cannot drive {grippers} grippers")
        self.encoder, self.mpc, self.grippers, self.bounded = encoder, mpc, grippers, bounded
        self.name = ControllerKind.TWO_AGENT if mpc.agents == 2 else ControllerKind.SINGLE
        self.dt = mpc.dt
        self.limits = check_limits(limits, grippers)
        if self.limits is not None:
            mpc.apply_gripper_limits(self.limits)
        self.last_plan: MPCPlan | None = None
        self.last_plan_mm: np.ndarray | None = None
        self.last_embeddings: np.ndarray | None = None

    def take_references(self, references: Sequence[np.ndarray]) -> None:
        """Each sensor's no-contact reference, in gripper order, for an encoder fed the frame minus it (the loop
        hands them over before the first step; see `control.loop.step.build_controller`)."""
        if self.encoder.needs_references:
            if len(references) != self.grippers:
                raise UsageError(f"controller needs {self.grippers} no-contact references, got {len(references)}")
            self.encoder.set_references(references)

    def step(
        self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray
    ) -> np.ndarray:
        """Target openings (mm): each gripper's first predicted opening, within its limits."""
        p = per_gripper(openings_mm, self.grippers, "openings")
        v = per_gripper(velocities_mm_s, self.grippers, "velocities")
        if len(frames) != self.grippers:
            raise UsageError(f"controller step needs {self.grippers} frames, got {len(frames)}")
        if self.mpc.agents == self.grippers:
            f = self.encoder.encode(frames)
            plan = self.mpc.plan_full(f, p, v, bounded=self.bounded)
            openings = plan.openings_mm
        else:  # single-agent MPC on each gripper: a batch of one-agent problems
            f = self.encoder.encode_batch(frames)
            plan = self.mpc.plan_full(f[:, None, :], p[:, None], v[:, None], bounded=self.bounded)
            openings = plan.openings_mm[:, 0, :]
        self.last_embeddings, self.last_plan, self.last_plan_mm = f, plan, openings
        return clamp_targets(openings[:, 0].copy(), self.limits)
