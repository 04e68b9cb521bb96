"""The bounded solve of one sample: OSQP, warm-started with only q, l and u updated, at a loose tolerance, then the
exact optimum on the bounds it found active (a KKT solve); relaxed bounds or the full-braking trajectory where the
state leaves no feasible plan. `TactileMPC` calls it only for samples whose closed-form plan breaks a bound.
"""

from __future__ import annotations

import numpy as np

from gripkit.control.mpc.bounds import MPCBounds
from gripkit.control.mpc.gains import Gains

CLOSED_FORM = "closed-form"
OSQP = "osqp"
OSQP_RELAXED = "osqp-relaxed"
"""OSQP found the bounds infeasible from the current state (e.g. too fast to stop before the stroke end);
the velocity/opening bounds were widened just enough to contain a full-braking trajectory and re-solved."""
RECOVERY = "recovery"
"""OSQP did not converge even on the relaxed bounds; the plan is the full-braking trajectory itself."""

_OSQP_INF = 1e30
OSQP_EPS = 1e-3
"""OSQP's tolerance: loose enough to find the active bounds in a few dozen ADMM iterations, after which the
plan is solved exactly on them (`BoundedQP._on_active_set`)."""
_OSQP_TIGHT_EPS = 1e-7
"""The tolerance of the rare second OSQP run when the first one's active set does not lead to the optimum."""
_ACTIVE_SET_ROUNDS = 20
"""At most this many KKT solves to settle the active set from OSQP's (almost always 1)."""


class BoundedQP:
    """One bundle's condensed QP under box bounds on its outputs [openings, velocities, accelerations]."""

    def __init__(self, gains: Gains, *, agents: int, horizon: int, dt: float, osqp_eps: float = OSQP_EPS) -> None:
        self.osqp_eps = osqp_eps
        self.agents, self.horizon, self.dt = agents, horizon, dt
        self._n_out = agents * horizon
        self._W_free = gains.W_free  # (3na, 3naN): the outputs at U = 0 (constraint offsets)
        self._W_q = gains.W_q  # (3na, naN): the QP's linear term q
        self._H = gains.H
        self._out_U = gains.out_U  # (3naN, naN): U -> outputs (the constraint matrix)
        self._H_inv = gains.H_inv
        self._H_inv_At = gains.H_inv_At
        self._M = gains.M_active  # A·H⁻¹·Aᵀ for the exact active-set solve
        self._solver = None

    def set_bounds(self, bounds: MPCBounds) -> tuple[np.ndarray, np.ndarray]:
        """Take checked `bounds`; return them per output (lower, upper), in the output layout."""
        N = self.horizon
        rep = lambda values: np.repeat(np.asarray(values, dtype=float), N)  # noqa: E731
        self._lo = np.concatenate([rep(bounds.p_min_mm), -rep(bounds.v_max_mm_s), -rep(bounds.a_max_mm_s2)])
        self._hi = np.concatenate([rep(bounds.p_max_mm), rep(bounds.v_max_mm_s), rep(bounds.a_max_mm_s2)])
        self._lo_osqp = np.maximum(self._lo, -_OSQP_INF)
        self._hi_osqp = np.minimum(self._hi, _OSQP_INF)
        self._bounds = bounds
        self._solver = None
        if bounds.active:  # set up now, not on the first bounded tick of a real-time loop
            self._osqp_solver()
        return self._lo, self._hi

    def solve(self, c: np.ndarray, *, bounded: bool = True) -> tuple[np.ndarray, str]:
        """The outputs of one sample c = [z, v, p] and the path that solved it (with `bounded` False: no bounds)."""
        lo, hi = (self._lo_osqp, self._hi_osqp) if bounded else (None, None)
        return self._osqp_one(c, lo, hi)

    def _osqp_one(
        self, c: np.ndarray, lo: np.ndarray | None, hi: np.ndarray | None
    ) -> tuple[np.ndarray, str]:
        """One bounded solve: update q, l, u of the warm-started problem; relax if the state is infeasible.

        The openings are finally clipped into the opening bounds (a no-op for an exact solution; OSQP alone
        meets bounds only to its tolerance), as the openings are what the grippers are commanded.
        """
        if lo is None or hi is None:
            lo = np.full(self._lo.shape, -_OSQP_INF)
            hi = np.full(self._hi.shape, _OSQP_INF)
        q = c @ self._W_q
        free = c @ self._W_free
        x = self._solve_exact(q, lo - free, hi - free)
        if x is not None:
            out, path = self._out_U @ x + free, OSQP
        else:
            recovery = self._recovery_outputs(c)
            lo_r = np.minimum(lo, recovery - 1e-6)
            hi_r = np.maximum(hi, recovery + 1e-6)
            x = self._solve_exact(q, lo_r - free, hi_r - free)
            out, path = (self._out_U @ x + free, OSQP_RELAXED) if x is not None else (recovery, RECOVERY)
        no = self._n_out
        np.clip(out[:no], lo[:no], hi[:no], out=out[:no])
        return out, path

    def _solve_exact(self, q: np.ndarray, l: np.ndarray, u: np.ndarray) -> np.ndarray | None:  # noqa: E741
        """OSQP (warm-started, only q, l, u updated), then the exact optimum on the bounds it found active.

        At a loose tolerance OSQP identifies the active bounds in a few dozen iterations; the KKT system
        on those bounds then gives the exact solution, accepted only if it is feasible and its multipliers
        have the right signs (so it is the optimum). Otherwise OSQP is rerun at a tight tolerance. None if
        OSQP finds the problem infeasible.
        """
        solver = self._osqp_solver()
        solution = _osqp_solve(solver, q, l, u)
        if solution is None:
            return None
        exact = self._on_active_set(*solution, q, l, u)
        if exact is not None:
            return exact
        solver.update_settings(eps_abs=_OSQP_TIGHT_EPS, eps_rel=_OSQP_TIGHT_EPS)
        try:
            tight = _osqp_solve(solver, q, l, u)
        finally:
            solver.update_settings(eps_abs=self.osqp_eps, eps_rel=self.osqp_eps)
        if tight is None:
            return solution[0]
        exact = self._on_active_set(*tight, q, l, u)
        return exact if exact is not None else tight[0]

    def _on_active_set(
        self, x: np.ndarray, y: np.ndarray, q: np.ndarray, l: np.ndarray, u: np.ndarray  # noqa: E741
    ) -> np.ndarray | None:
        """The exact optimum, from the bounds OSQP found active: solve the KKT system with them as equalities,
        release those whose multiplier has the wrong sign, add those the solution breaks, and repeat (a
        few rounds at most). None if that does not settle on a point that is feasible with right-signed
        multipliers, i.e. on the optimum.

        With x_u = −H⁻¹q the unconstrained optimum and M = A·H⁻¹·Aᵀ (precomputed), the equalities A_S·x = b_S
        give multipliers M_SS·λ = A_S·x_u − b_S and x = x_u − H⁻¹A_Sᵀ·λ: one small solve per round."""
        A = self._out_U
        z = A @ x
        y_tol = 1e-6 * max(1.0, float(np.abs(y).max()))
        near = 10 * self.osqp_eps * (1.0 + np.abs(z))
        side = np.zeros(z.size, dtype=np.int8)  # -1: held at its lower bound, +1: at its upper bound
        side[(y < -y_tol) & (z - l <= near)] = -1
        side[(y > y_tol) & (u - z <= near)] = 1
        x_free = -(self._H_inv @ q)
        z_free = A @ x_free
        for _ in range(_ACTIVE_SET_ROUNDS):
            active = np.flatnonzero(side)
            if active.size:
                target = np.where(side[active] < 0, l[active], u[active])
                try:
                    multipliers = np.linalg.solve(self._M[np.ix_(active, active)], z_free[active] - target)
                except np.linalg.LinAlgError:
                    return None
                m_tol = 1e-9 * max(1.0, float(np.abs(multipliers).max()))
                wrong = active[multipliers * side[active] < -m_tol]  # pulling the wrong way: release it
                if wrong.size:
                    side[wrong] = 0
                    continue
                z_exact = z_free - self._M[:, active] @ multipliers
                if np.abs(z_exact[active] - target).max() > 1e-7 * (1.0 + np.abs(target).max()):
                    return None  # dependent bounds: M_SS is (nearly) singular
            else:
                multipliers, z_exact = np.zeros(0), z_free
            tol = 1e-9 * (1.0 + np.abs(z_exact))
            below, above = z_exact < l - tol, z_exact > u + tol
            if not (below.any() or above.any()):
                return x_free - self._H_inv_At[:, active] @ multipliers
            side[below], side[above] = -1, 1
        return None

    def _osqp_solver(self):  # noqa: ANN202 - osqp.OSQP, imported lazily
        if self._solver is None:
            import osqp
            from scipy import sparse

            solver = osqp.OSQP()
            m = self._out_U.shape[0]
            solver.setup(
                sparse.triu(sparse.csc_matrix(self._H), format="csc"),
                np.zeros(self._H.shape[0]),
                sparse.csc_matrix(self._out_U),
                np.full(m, -_OSQP_INF),
                np.full(m, _OSQP_INF),
                verbose=False,
                warm_starting=True,
                polishing=False,  # OSQP 1.x prints an unguarded line when polishing finds no active set
                eps_abs=self.osqp_eps,
                eps_rel=self.osqp_eps,
                max_iter=4000,
            )
            self._solver = solver
        return self._solver

    def _recovery_outputs(self, c: np.ndarray) -> np.ndarray:
        """Brake as hard as the acceleration bound allows and steer back into the opening bounds.

        Every bound but velocity/opening holds along it, so widening those two to contain it always
        leaves a feasible problem.
        """
        na, N, dt = self.agents, self.horizon, self.dt
        b = self._bounds
        a_max = np.asarray(b.a_max_mm_s2)
        v_max = np.asarray(b.v_max_mm_s)
        p_lo, p_hi = np.asarray(b.p_min_mm), np.asarray(b.p_max_mm)
        v = c[na : 2 * na].copy()
        p = c[2 * na :].copy()
        openings = np.empty((na, N))
        velocities = np.empty((na, N))
        accelerations = np.empty((na, N))
        for k in range(N):
            v_goal = np.clip((np.clip(p, p_lo, p_hi) - p) / (2 * dt), -v_max, v_max)
            a = np.clip((v_goal - v) / dt, -a_max, a_max)
            p = p + dt * v + 0.5 * dt * dt * a
            v = v + dt * a
            openings[:, k], velocities[:, k], accelerations[:, k] = p, v, a
        return np.concatenate([openings.ravel(), velocities.ravel(), accelerations.ravel()])


def _osqp_solve(
    solver, q: np.ndarray, l: np.ndarray, u: np.ndarray  # noqa: ANN001, E741
) -> tuple[np.ndarray, np.ndarray] | None:
    """Update only q, l, u and solve; the primal and dual solution, or None if OSQP did not solve it."""
    import osqp

    solver.update(q=q, l=l, u=u)
    result = solver.solve(raise_error=False)
    if result.info.status_val not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        return None
    return np.array(result.x), np.array(result.y)
