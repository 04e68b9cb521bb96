"""The learned tactile MPC, single- and two-agent, exactly as `shared/reference/controller.md`.

Per agent the state is x = [f (M); p; v]: tactile embedding, opening (mm) and opening velocity (mm/s);
the control is the opening acceleration a (mm/s²). Closing is a negative velocity. Two agents share their
parameters and are coupled through C_f (f_i' = f_i + A_f·v_i + C_f·v_j) and the cost coupling α·Qc.

Two solve paths that agree:

* **closed form** — unconstrained, the plan is an affine map of X_0. Everything that depends only on the
  weights is computed once in `TactileMPC.__init__`; a plan is then one small product per call. The
  embedding enters the QP only through z = Dᵀ·Q_ff·f (one number per agent, D holding the columns of how
  each agent's velocity moves the embeddings), so the per-call work is `[z, v, p] @ W` with W of shape
  (3·agents, 3·agents·N) — exact, not an approximation (see `gains.compact_gains`).
* **OSQP** — box bounds on acceleration, velocity and opening (the gripper's stroke and the sensor's safe
  minimum), warm-started, updating only q, l and u per tick. `plan(..., bounded=True)` uses it only for
  the samples whose closed-form plan breaks a bound, so the closed form is used whenever no bound is
  active. OSQP runs at a loose tolerance and its active bounds are then made exact with a KKT solve (the
  job of OSQP's own "polishing", which in OSQP 1.x prints to stdout when it finds no active bound), so
  both paths agree to rounding where they meet.

The formulation is `gains.py`'s, the bounded solve `qp.py`'s, the bounds `bounds.py`'s.

Plans are returned as the N predicted openings p_1..p_N of each agent; the first is the command.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from gripkit.control.bundle.contents import WeightsBundle
from gripkit.control.bundle.weights import load_weights
from gripkit.control.mpc.bounds import MPCBounds
from gripkit.control.mpc.gains import compact_gains
from gripkit.control.mpc.qp import CLOSED_FORM, OSQP_EPS, BoundedQP
from gripkit.drivers.base import GripperLimits
from gripkit.errors import ConfigError, UsageError

_BOUND_TOL = 1e-7
"""Slack when checking a closed-form plan against its bounds (mm, mm/s, mm/s²)."""


@dataclass(frozen=True)
class MPCPlan:
    """A full plan: per agent the predicted openings p_1..p_N, velocities v_1..v_N, accelerations a_0..a_{N-1}.

    Arrays have shape (agents, N) or (B, agents, N); `paths` names the solve path of each sample.
    """

    openings_mm: np.ndarray
    velocities_mm_s: np.ndarray
    accelerations_mm_s2: np.ndarray
    paths: tuple[str, ...]


class TactileMPC:
    """The MPC layer of a weights bundle, ready to plan; build it with `load_mpc` or from a bundle."""

    def __init__(self, bundle: WeightsBundle, *, osqp_eps: float = OSQP_EPS) -> None:
        self.bundle = bundle
        self.osqp_eps = osqp_eps
        self.agents: int = bundle.agents
        self.horizon: int = bundle.horizon
        self.embedding_size: int = bundle.embedding_size
        self.dt: float = bundle.dt
        na, M, N = self.agents, self.embedding_size, self.horizon
        self._f_shape = (na, M)
        self._pv_shape = (na,)
        self._n_out = na * N

        try:
            with np.errstate(all="ignore"):  # overflow shows as non-finite matrices, refused below
                gains = compact_gains(bundle)
        except np.linalg.LinAlgError as exc:
            raise ConfigError(f"{bundle.source}: the MPC's condensed QP cannot be solved ({exc})") from exc
        matrices = (gains.R, gains.W, gains.W_free, gains.W_q, gains.H, gains.K, gains.H_inv, gains.M_active)
        if not all(np.isfinite(m).all() for m in matrices):
            raise ConfigError(
                f"{bundle.source}: the MPC built from these weights overflows (its condensed QP is not finite): "
                f"A_f, L_q, Q_v, P or dt is far too large"
            )
        self._R_t = np.ascontiguousarray(gains.R.T)  # (na, na·M): z = R_t @ f_flat
        self._W = gains.W  # (3na, 3naN): [z, v, p] -> [openings, velocities, accelerations]
        self._W_open = np.ascontiguousarray(gains.W[:, : self._n_out])
        self._K = gains.K
        self._qp = BoundedQP(gains, agents=na, horizon=N, dt=self.dt, osqp_eps=osqp_eps)
        self._closed_paths: dict[int, tuple[str, ...]] = {}
        self.last_paths: tuple[str, ...] = ()

        self._weight_bounds = MPCBounds(
            a_max_mm_s2=(bundle.a_max if bundle.a_max is not None else math.inf,) * na,
            v_max_mm_s=(bundle.v_max if bundle.v_max is not None else math.inf,) * na,
            p_min_mm=(bundle.p_min if bundle.p_min is not None else -math.inf,) * na,
            p_max_mm=(bundle.p_max if bundle.p_max is not None else math.inf,) * na,
        )
        self._set_bounds(self._weight_bounds)

    # ---------------------------------------------------------------- bounds
    @property
    def weight_bounds(self) -> MPCBounds:
        """The optional bounds stored in the weights file (inf where absent)."""
        return self._weight_bounds

    @property
    def bounds(self) -> MPCBounds:
        """The bounds the bounded path enforces: the weights' bounds intersected with those set here."""
        return self._bounds

    @bounds.setter
    def bounds(self, value: MPCBounds) -> None:
        self._set_bounds(self._weight_bounds.tighten(value))

    def apply_gripper_limits(self, limits: GripperLimits | Sequence[GripperLimits]) -> MPCBounds:
        """Bound openings by each gripper's stroke and safe minimum and speed by its limit; return the result.

        A single-agent MPC that plans for several grippers gets the tightest of their limits.
        """
        items = [limits] if isinstance(limits, GripperLimits) else list(limits)
        if not items:
            raise UsageError("apply_gripper_limits needs at least one GripperLimits")
        if len(items) != self.agents:
            if self.agents != 1:
                raise UsageError(f"{len(items)} gripper limits given for a {self.agents}-agent MPC")
            items = [
                GripperLimits(
                    min_opening_mm=max(lim.min_opening_mm for lim in items),
                    max_opening_mm=min(lim.max_opening_mm for lim in items),
                    max_speed_mm_s=min(lim.max_speed_mm_s for lim in items),
                    max_force_pct=min(lim.max_force_pct for lim in items),
                )
            ]
        self.bounds = MPCBounds.from_gripper_limits(items)
        return self._bounds

    def _set_bounds(self, bounds: MPCBounds) -> None:
        na = self.agents
        fields = (bounds.a_max_mm_s2, bounds.v_max_mm_s, bounds.p_min_mm, bounds.p_max_mm)
        if any(len(f) != na for f in fields):
            raise UsageError(f"MPC bounds need one value per agent ({na}), got {bounds}")
        for i in range(na):
            a_max, v_max = bounds.a_max_mm_s2[i], bounds.v_max_mm_s[i]
            p_min, p_max = bounds.p_min_mm[i], bounds.p_max_mm[i]
            if any(math.isnan(x) for x in (a_max, v_max, p_min, p_max)):
                raise UsageError(f"MPC bounds of agent {i + 1} contain NaN")
            if a_max <= 0 or v_max <= 0:
                raise UsageError(f"MPC bounds of agent {i + 1} need a_max and v_max > 0, got {a_max}, {v_max}")
            if not p_min < p_max:
                raise ConfigError(
                    f"MPC opening bounds of agent {i + 1} are empty: p_min {p_min:g} mm >= p_max {p_max:g} mm "
                    f"(the weights' bounds and the gripper limits do not overlap)"
                )
        lo, hi = self._qp.set_bounds(bounds)
        self._lo_check, self._hi_check = lo - _BOUND_TOL, hi + _BOUND_TOL
        self._output_bounds = (lo, hi)
        self._bounds = bounds
        self._bounded = bounds.active

    # ---------------------------------------------------------------- planning
    def plan(self, f: np.ndarray, p: np.ndarray, v: np.ndarray, *, bounded: bool = False) -> np.ndarray:
        """The predicted openings (mm) p_1..p_N of each agent: shape (agents, N) or (B, agents, N).

        `f` is (agents, M) or (B, agents, M); `p` (mm) and `v` (mm/s) are (agents,) or (B, agents).
        With `bounded`, samples whose closed-form plan breaks a bound are re-solved with OSQP.
        """
        c, batch = self._compact(f, p, v)
        n = c.shape[0]
        if bounded and self._bounded:
            full, self.last_paths = self._solve_bounded(c, "auto")
            out = full[:, : self._n_out]
        else:
            out = c @ self._W_open
            paths = self._closed_paths.get(n)
            if paths is None:
                paths = self._closed_paths[n] = (CLOSED_FORM,) * n
            self.last_paths = paths
        if batch:
            return out.reshape(n, self.agents, self.horizon)
        return out.reshape(self.agents, self.horizon)

    def plan_full(
        self,
        f: np.ndarray,
        p: np.ndarray,
        v: np.ndarray,
        *,
        bounded: bool = False,
        solver: Literal["auto", "osqp"] = "auto",
    ) -> MPCPlan:
        """The whole plan (openings, velocities, accelerations) and which path solved each sample.

        `solver="osqp"` forces the OSQP path (with the current bounds if `bounded`, else with none): the
        tests use it to check that both paths agree.
        """
        if solver not in ("auto", "osqp"):
            raise UsageError(f"unknown MPC solver {solver!r} (use 'auto' or 'osqp')")
        c, batch = self._compact(f, p, v)
        if solver == "osqp" or (bounded and self._bounded):
            out, paths = self._solve_bounded(c, solver, use_bounds=bounded)
        else:
            out = c @ self._W
            paths = (CLOSED_FORM,) * c.shape[0]
        self.last_paths = paths
        shape = (c.shape[0], self.agents, self.horizon) if batch else (self.agents, self.horizon)
        no = self._n_out
        return MPCPlan(
            openings_mm=out[:, :no].reshape(shape),
            velocities_mm_s=out[:, no : 2 * no].reshape(shape),
            accelerations_mm_s2=out[:, 2 * no :].reshape(shape),
            paths=paths,
        )

    @property
    def output_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounds per output (lower, upper) in the layout [openings, velocities, accelerations], agent-major."""
        return self._output_bounds

    def gain_matrix(self) -> np.ndarray:
        """K with openings = K·X_0 in the reference's layout: rows agent-major (agent, k = 1..N), columns the
        joint state [f1, p1, v1, f2, p2, v2]. The column of each agent's own p is exactly 1."""
        return self._K.copy()

    # ---------------------------------------------------------------- internals
    def _compact(self, f: np.ndarray, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, bool]:
        """Check shapes and reduce the inputs to c = [z, v, p] of shape (B, 3·agents)."""
        f = np.asarray(f, dtype=float)
        p = np.asarray(p, dtype=float)
        v = np.asarray(v, dtype=float)
        na = self.agents
        if f.shape == self._f_shape:
            batch, n = False, 1
            expected = self._pv_shape
        elif f.ndim == 3 and f.shape[1:] == self._f_shape:
            batch, n = True, f.shape[0]
            expected = (n, na)
        else:
            raise UsageError(
                f"MPC embeddings f have shape {f.shape}, expected ({na}, {self.embedding_size}) "
                f"or (B, {na}, {self.embedding_size})"
            )
        if p.shape != expected or v.shape != expected:
            raise UsageError(
                f"MPC openings p {p.shape} and velocities v {v.shape} must both have shape {expected} "
                f"to match f {f.shape}"
            )
        # Filled transposed, (3·agents, B): each block is then one contiguous write.
        c_t = np.empty((3 * na, n))
        np.matmul(self._R_t, f.reshape(n, -1).T, out=c_t[:na])
        c_t[na : 2 * na] = v.reshape(n, na).T
        c_t[2 * na :] = p.reshape(n, na).T
        if not np.isfinite(c_t).all():
            raise UsageError("MPC inputs contain NaN or inf (embeddings, openings or velocities)")
        return c_t.T, batch

    def _solve_bounded(
        self, c: np.ndarray, solver: str, *, use_bounds: bool = True
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """Closed form where it respects the bounds, OSQP (warm-started) for the rest."""
        out = c @ self._W
        n = c.shape[0]
        if solver == "osqp":
            todo = np.arange(n)
        else:
            excess = np.maximum(self._lo_check - out, out - self._hi_check)
            todo = np.flatnonzero(excess.max(axis=1) > 0.0)
            if not todo.size:
                return out, self._closed_paths.get(n) or self._closed_paths.setdefault(n, (CLOSED_FORM,) * n)
        paths = [CLOSED_FORM] * n
        for i in todo:
            out[i], paths[i] = self._qp.solve(c[i], bounded=use_bounds)
        return out, tuple(paths)


def load_mpc(path: str | Path) -> TactileMPC:
    """Load a weights bundle (checked; `ConfigError` naming the file and array) and build its MPC."""
    return TactileMPC(load_weights(path))
