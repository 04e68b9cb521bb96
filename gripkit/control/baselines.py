"""LeTac-MPC's model-based baselines, per gripper and independent of each other (the common interface is
`opening.py`'s, the learned controller `learned.py`'s; every controller is built in `factory.py`).

Contact area c (`contact_area.ContactArea`): the frame against the sensor's no-contact reference of the run — both
resized to the Mini's 320×240, blurred 5×5, per-pixel largest channel difference > 15 (of 255), a 7×7
morphological opening (as the follow-up), count the pixels. The follow-up thresholds a reconstructed depth map instead;
gripkit has no depth model, and the colour difference is what that depth is reconstructed from. Marker
displacement d = 0 as in the follow-up, so d only enters through the target c_ref + q_d·d.

Sign convention: everything is an **opening** in mm; closing = the opening decreases (v < 0). LeTac's PD
law is written for the WSG-50's width, already an opening, and is used unchanged. LeTac's MPC uses a
closing velocity (p' = p − dt·v, c' = c + k_c·dt·v); here v is the opening velocity, so c' = c − k_c·dt·v.

Rescaling (`rescaled_constants`). LeTac's constants are in pixels of their GelSight at 60 Hz; neither
their image size nor their mm/px is recorded. Assumption: their target contact c_ref = 1000 px is the
same physical area as the follow-up's target on a GelSight Mini at 320×240 (0.0634 mm/px), c_ref = 3500 px
≈ 14 mm², i.e. one of their pixels ≈ s = 3.5 of ours (≈ 0.119 mm/px). Areas scale by s; gains that
multiply an area by 1/s; the quadratic weight on area by 1/s²; the PD's per-tick proportional gain by
60 Hz / rate so that it closes at the same mm/s. mm, mm/s and mm/s² values are unchanged.

| constant | LeTac (their px, 60 Hz) | rule | gripkit (Mini px at 320×240, rate r) |
|---|---|---|---|
| c_ref | 1000 px | × s | 3500 px (≈ 14 mm²) |
| q_d | 2 | — (d = 0) | 2 |
| k_p | 1/40000 mm/px per tick | × 60/(r·s) | 1/23333 mm/px per tick at 10 Hz |
| k_d | 1/6000 mm/px | ÷ s | 1/21000 mm/px |
| k_c | 36000 px/mm | × s | 126000 px/mm |
| q_c | 36 | ÷ s² | 2.94 |
| q_v, q_a, terminal, N | 1, 2, ×5, 15 | — | 1, 2, ×5, 15 (the horizon spans N·dt) |
| a_max, v_max | 30 mm/s², 10 mm/s | — | 30 mm/s², 10 mm/s (and the gripper's limits) |

Like the originals, the model-based baselines expect to start near contact: with no contact, the MPC's
stiff model believes a few hundredths of a millimetre of closing suffice and closes very slowly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gripkit.control.contact_area import ContactArea
from gripkit.control.defaults import ControllerKind
from gripkit.control.mpc.gains import condense
from gripkit.control.opening import check_limits, clamp_targets, per_gripper
from gripkit.drivers.base import GripperLimits
from gripkit.errors import UsageError

LETAC_RATE_HZ = 60.0
LETAC_AREA_SCALE = 3.5
"""Mini pixels (320×240) per LeTac pixel, from matching the two target areas (see the module docstring)."""


# --------------------------------------------------------------------------- constants
@dataclass(frozen=True)
class ContactAreaConstants:
    """The baselines' constants in Mini pixels; `rescaled_constants` builds them from LeTac's."""

    c_ref_px: float
    q_d: float
    k_p_mm_per_px: float
    k_d_mm_per_px: float
    k_c_px_per_mm: float
    q_c: float
    q_v: float
    q_a: float
    terminal: float
    horizon: int
    a_max_mm_s2: float
    v_max_mm_s: float
    rate_hz: float


def rescaled_constants(rate_hz: float, *, area_scale: float = LETAC_AREA_SCALE) -> ContactAreaConstants:
    """LeTac's constants (their pixels, 60 Hz) rescaled to Mini pixels and a control rate (table above)."""
    if not rate_hz > 0 or not area_scale > 0:
        raise UsageError(f"rescaled_constants needs rate_hz > 0 and area_scale > 0, got {rate_hz}, {area_scale}")
    s = area_scale
    return ContactAreaConstants(
        c_ref_px=1000.0 * s,
        q_d=2.0,
        k_p_mm_per_px=(1.0 / 40000.0) * LETAC_RATE_HZ / (rate_hz * s),
        k_d_mm_per_px=(1.0 / 6000.0) / s,
        k_c_px_per_mm=36000.0 * s,
        q_c=36.0 / (s * s),
        q_v=1.0,
        q_a=2.0,
        terminal=5.0,
        horizon=15,
        a_max_mm_s2=30.0,
        v_max_mm_s=10.0,
        rate_hz=rate_hz,
    )


class _ContactAreaBase:
    """Per-gripper contact area against each sensor's no-contact reference."""

    def __init__(
        self,
        references: Sequence[np.ndarray],
        *,
        dt_s: float,
        limits: Sequence[GripperLimits] | None = None,
        constants: ContactAreaConstants | None = None,
    ) -> None:
        if not dt_s > 0:
            raise UsageError(f"controller period dt_s must be > 0, got {dt_s}")
        self.references = tuple(np.asarray(r) for r in references)
        self.grippers = len(self.references)
        if self.grippers < 1:
            raise UsageError("a contact-area controller needs one no-contact reference frame per sensor")
        self._contact = ContactArea(self.references)
        self.dt = float(dt_s)
        self.limits = check_limits(limits, self.grippers)
        self.constants = constants or rescaled_constants(1.0 / self.dt)
        self.last_plan_mm: np.ndarray | None = None
        self.last_contact_px: np.ndarray | None = None
        self._prepare()

    def _prepare(self) -> None:
        """What a controller sets up once its settings are known (the model MPC: its solvers); none here."""

    def contact_areas(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        """c per gripper, in Mini pixels."""
        if len(frames) != self.grippers:
            raise UsageError(f"controller step needs {self.grippers} frames, got {len(frames)}")
        areas = np.array([self._contact.area_px(i, frame) for i, frame in enumerate(frames)], float)
        self.last_contact_px = areas
        return areas


class ContactAreaPD(_ContactAreaBase):
    """LeTac's PD on contact area, one per gripper: pos += (c − (c_ref + q_d·d))·k_p + (c − c_prev)·k_d.

    `pos` is the current opening given to `step` (the loop feeds back the commanded opening, as the
    public deployments do); too little contact (c < c_ref) closes, too much opens.
    """

    name = ControllerKind.PD
    _previous: np.ndarray | None = None
    """The contact areas of the previous step (None before the first)."""

    def step(
        self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray
    ) -> np.ndarray:
        """Target openings (mm) per gripper; the first step has no derivative term."""
        k = self.constants
        openings = per_gripper(openings_mm, self.grippers, "openings")
        per_gripper(velocities_mm_s, self.grippers, "velocities")
        c = self.contact_areas(frames)
        previous = c if self._previous is None else self._previous
        displacement = 0.0  # d = 0, as in the follow-up
        error = c - (k.c_ref_px + k.q_d * displacement)
        targets = openings + error * k.k_p_mm_per_px + (c - previous) * k.k_d_mm_per_px
        self._previous = c
        return clamp_targets(targets, self.limits)


class ContactAreaMPC(_ContactAreaBase):
    """LeTac's model-based MPC on contact area with OSQP, one independent problem per gripper.

    State [c, p, v] (LeTac's −d is 0 and only shifts the target to c_ref + q_d·d), c' = c − k_c·dt·v,
    p' = p + dt·v + ½dt²·a, v' = v + dt·a; cost q_c(c − q_d·d − c_ref)² + q_v·v² per step, ×terminal at
    N, q_a·a²; |a| ≤ a_max, |v| ≤ v_max and, with limits, the gripper's opening range. The velocity fed
    in is clipped to ±v_max first (LeTac propagates its own bounded state). If OSQP cannot solve a
    gripper's problem, that gripper holds its current opening.
    """

    name = ControllerKind.MODEL_MPC

    def _prepare(self) -> None:
        """One OSQP problem per gripper, condensed over the horizon and warm-started from step to step."""
        import osqp
        from scipy import sparse

        k, dt, N = self.constants, self.dt, self.constants.horizon
        A = np.array([[1.0, 0.0, -k.k_c_px_per_mm * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        B = np.array([[0.0], [0.5 * dt * dt], [dt]])
        self._T, S = condense(A, B, N)
        weights = np.ones(N)
        weights[-1] = k.terminal
        self._Qbar = np.kron(np.diag(weights), np.diag([k.q_c, 0.0, k.q_v]))
        self._SQ = 2 * S.T @ self._Qbar
        H = 2 * (k.q_a * np.eye(N) + S.T @ self._Qbar @ S)
        self._S = S
        rows_v, rows_p = np.arange(N) * 3 + 2, np.arange(N) * 3 + 1
        self._A_con = np.vstack([np.eye(N), S[rows_v], S[rows_p]])
        self._rows_v, self._rows_p = rows_v, rows_p
        self._solvers = []
        for _ in range(self.grippers):
            solver = osqp.OSQP()
            m = self._A_con.shape[0]
            solver.setup(
                sparse.triu(sparse.csc_matrix(H), format="csc"),
                np.zeros(N),
                sparse.csc_matrix(self._A_con),
                np.full(m, -1e30),
                np.full(m, 1e30),
                verbose=False,
                warm_starting=True,
                polishing=False,
                eps_abs=1e-4,
                eps_rel=1e-4,
                max_iter=8000,
            )
            self._solvers.append(solver)

    def step(
        self, frames: Sequence[np.ndarray], openings_mm: np.ndarray, velocities_mm_s: np.ndarray
    ) -> np.ndarray:
        """Target openings (mm): each gripper's first predicted opening."""
        import osqp

        k, N = self.constants, self.constants.horizon
        openings = per_gripper(openings_mm, self.grippers, "openings")
        velocities = np.clip(per_gripper(velocities_mm_s, self.grippers, "velocities"), -k.v_max_mm_s, k.v_max_mm_s)
        c = self.contact_areas(frames)
        reference = np.tile([k.c_ref_px + k.q_d * 0.0, 0.0, 0.0], N)
        targets = openings.copy()
        plans = np.repeat(openings[:, None], N, axis=1)
        for i, solver in enumerate(self._solvers):
            x0 = np.array([c[i], openings[i], velocities[i]])
            free = self._T @ x0
            q = self._SQ @ (free - reference)
            p_lo, p_hi = (-1e30, 1e30)
            if self.limits is not None:
                p_lo, p_hi = self.limits[i].min_opening_mm, self.limits[i].max_opening_mm
            v_free, p_free = free[self._rows_v], free[self._rows_p]
            lo = np.concatenate([np.full(N, -k.a_max_mm_s2), -k.v_max_mm_s - v_free, p_lo - p_free])
            hi = np.concatenate([np.full(N, k.a_max_mm_s2), k.v_max_mm_s - v_free, p_hi - p_free])
            solver.update(q=q, l=lo, u=hi)
            result = solver.solve(raise_error=False)
            if result.info.status_val not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
                continue  # hold this gripper's opening
            predicted = self._S[self._rows_p] @ result.x + free[self._rows_p]
            plans[i] = predicted
            targets[i] = predicted[0]
        self.last_plan_mm = plans
        return clamp_targets(targets, self.limits)
