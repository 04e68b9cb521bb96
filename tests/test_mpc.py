"""The tactile MPC: both solve paths against each other and against a QP built independently here."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gripkit.control.bundle.checks import check_bundle
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.weights import save_weights
from gripkit.control.mpc.bounds import MPCBounds
from gripkit.control.mpc.controller import TactileMPC, load_mpc
from gripkit.control.mpc.qp import CLOSED_FORM, OSQP, OSQP_RELAXED, RECOVERY
from gripkit.drivers.base import GripperLimits
from gripkit.errors import ConfigError, UsageError

KINDS = ("single", "two-agent")


def random_bundle(kind: str, seed: int, **changes):
    """A valid bundle with random dynamics and cost (the checks of the weights loader pass on it)."""
    rng = np.random.default_rng(seed)
    base = init_weights(kind)
    M = base.embedding_size
    values = {
        "A_f": rng.normal(0, 0.3, M),
        "L_q": np.eye(M) + rng.normal(0, 0.5, (M, M)) / math.sqrt(M),
        "a_max": None,
        "v_max": None,
        "p_min": None,
        "p_max": None,
    }
    if kind == "two-agent":
        values.update(C_f=rng.normal(0, 0.1, M), L_qc=rng.normal(0, 1.0, (M, M)) / math.sqrt(M) * 0.4, alpha=0.3)
    values.update(changes)
    bundle = dataclasses.replace(base, **values)
    check_bundle(bundle)
    return bundle


def random_state(mpc: TactileMPC, rng: np.random.Generator, batch: int | None = None):
    shape = (mpc.agents,) if batch is None else (batch, mpc.agents)
    f = rng.normal(0, 1.0, (*shape, mpc.embedding_size))
    return f, rng.uniform(10, 70, shape), rng.normal(0, 5, shape)


# --------------------------------------------------------------------------- an independent construction
def rollout(b, f0, p0, v0, accelerations):
    """Simulate the equations of the reference step by step (no matrices): states X_1..X_N per agent."""
    na = b.agents
    f, p, v = [x.astype(float).copy() for x in (f0, p0, v0)]
    states = []
    for k in range(b.horizon):
        a = accelerations[k]
        f_next = [f[i] + b.A_f * v[i] + (b.C_f * v[1 - i] if na == 2 else 0.0) for i in range(na)]
        p_next = p + b.dt * v + 0.5 * b.dt**2 * a
        v_next = v + b.dt * a
        f, p, v = np.array(f_next), p_next, v_next
        states.append((f.copy(), p.copy(), v.copy()))
    return states


def cost(b, f0, p0, v0, U):
    """J of the reference plus the ½·eps·|U|² the condensed Hessian's eps·I adds."""
    accelerations = U.reshape(b.horizon, b.agents)
    W0 = b.L_q @ b.L_q.T + b.eps * np.eye(b.embedding_size)
    total = b.Q_a * float(U @ U) + 0.5 * b.eps * float(U @ U)
    for k, (f, _p, v) in enumerate(rollout(b, f0, p0, v0, accelerations)):
        step = sum(f[i] @ W0 @ f[i] + b.Q_v * v[i] ** 2 for i in range(b.agents))
        if b.agents == 2:
            Wc = b.L_qc @ b.L_qc.T + b.eps * np.eye(b.embedding_size)
            step += 2 * b.alpha * (f[0] @ Wc @ f[1] + b.Q_v * v[0] * v[1])
        total += (b.P if k == b.horizon - 1 else 1.0) * step
    return total


def independent_plan(b, f0, p0, v0):
    """Build H and g of the quadratic cost by evaluating it (exact for a quadratic), solve with numpy."""
    n = b.agents * b.horizon
    basis = np.eye(n)
    j0 = cost(b, f0, p0, v0, np.zeros(n))
    single = [cost(b, f0, p0, v0, basis[i]) for i in range(n)]
    minus = [cost(b, f0, p0, v0, -basis[i]) for i in range(n)]
    g = np.array([(single[i] - minus[i]) / 2 for i in range(n)])
    H = np.empty((n, n))
    for i in range(n):
        H[i, i] = single[i] + minus[i] - 2 * j0
        for j in range(i):
            H[i, j] = H[j, i] = cost(b, f0, p0, v0, basis[i] + basis[j]) - single[i] - single[j] + j0
    U = np.linalg.solve(H, -g)
    accelerations = U.reshape(b.horizon, b.agents)
    states = rollout(b, f0, p0, v0, accelerations)
    openings = np.array([s[1] for s in states]).T
    velocities = np.array([s[2] for s in states]).T
    return openings, velocities, accelerations.T, H, g


@pytest.mark.parametrize("kind", KINDS)
def test_closed_form_matches_an_independently_built_qp(kind: str) -> None:
    b = random_bundle(kind, seed=1)
    mpc = TactileMPC(b)
    rng = np.random.default_rng(2)
    for _ in range(2):
        f, p, v = random_state(mpc, rng)
        openings, velocities, accelerations, _, _ = independent_plan(b, f, p, v)
        plan = mpc.plan_full(f, p, v)
        assert plan.paths == (CLOSED_FORM,)
        np.testing.assert_allclose(plan.openings_mm, openings, rtol=0, atol=1e-7)
        np.testing.assert_allclose(plan.velocities_mm_s, velocities, rtol=0, atol=1e-7)
        np.testing.assert_allclose(plan.accelerations_mm_s2, accelerations, rtol=0, atol=1e-6)
        np.testing.assert_allclose(mpc.plan(f, p, v), openings, rtol=0, atol=1e-7)


@pytest.mark.parametrize("kind", KINDS)
def test_osqp_path_agrees_with_closed_form_when_no_bound_is_active(kind: str) -> None:
    b = random_bundle(kind, seed=3)
    rng = np.random.default_rng(4)
    tight = TactileMPC(b, osqp_eps=1e-9)
    default = TactileMPC(b)  # loose OSQP, then solved exactly on the active set it finds
    for _ in range(3):
        f, p, v = random_state(default, rng)
        exact = default.plan_full(f, p, v)
        for mpc, tolerance in ((tight, 1e-6), (default, 1e-6)):
            forced = mpc.plan_full(f, p, v, solver="osqp")
            assert forced.paths == (OSQP,)
            np.testing.assert_allclose(forced.openings_mm, exact.openings_mm, rtol=0, atol=tolerance)
            np.testing.assert_allclose(forced.velocities_mm_s, exact.velocities_mm_s, rtol=0, atol=10 * tolerance)


@pytest.mark.parametrize("kind", KINDS)
def test_plan_is_affine_with_unit_coefficient_on_the_current_opening(kind: str) -> None:
    mpc = TactileMPC(random_bundle(kind, seed=5))
    na, M, N = mpc.agents, mpc.embedding_size, mpc.horizon
    K = mpc.gain_matrix()
    assert K.shape == (na * N, na * (M + 2))
    for i in range(na):
        p_col = i * (M + 2) + M
        assert np.array_equal(K[i * N : (i + 1) * N, p_col], np.ones(N))  # exactly 1, not approximately
        for j in range(na):
            if j != i:
                assert np.array_equal(K[j * N : (j + 1) * N, p_col], np.zeros(N))
    rng = np.random.default_rng(6)
    (f1, p, v1), (f2, _, v2) = random_state(mpc, rng), random_state(mpc, rng)
    zero = mpc.plan(np.zeros_like(f1), p, np.zeros_like(v1))
    np.testing.assert_allclose(zero, np.repeat(p[:, None], N, axis=1), atol=1e-12)  # at rest it holds
    a, c = mpc.plan(f1, p, v1) - zero, mpc.plan(f2, p, v2) - zero
    np.testing.assert_allclose(mpc.plan(f1 + f2, p, v1 + v2) - zero, a + c, atol=1e-9)
    np.testing.assert_allclose(mpc.plan(3 * f1, p, 3 * v1) - zero, 3 * a, atol=1e-9)
    shift = np.arange(1, na + 1) * 2.5
    np.testing.assert_allclose(mpc.plan(f1, p + shift, v1), mpc.plan(f1, p, v1) + shift[:, None], atol=1e-12)
    state = np.concatenate([np.concatenate([f1[i], [p[i], v1[i]]]) for i in range(na)])
    np.testing.assert_allclose((K @ state).reshape(na, N), mpc.plan(f1, p, v1), atol=1e-9)


def kkt_residual(b, f, p, v, plan, lo, hi):
    """Check optimality of a bounded plan independently: stationarity with signed multipliers on the
    bounds it touches (found by least squares), and primal feasibility."""
    openings, velocities, accelerations, H, g = independent_plan(b, f, p, v)
    U = plan.accelerations_mm_s2.T.reshape(-1)
    n = U.size

    def outputs(u):  # [openings, velocities, accelerations], agent-major, from a rollout of u
        states = rollout(b, f, p, v, u.reshape(b.horizon, b.agents))
        openings = np.array([s[1] for s in states]).T.ravel()
        velocities = np.array([s[2] for s in states]).T.ravel()
        return np.concatenate([openings, velocities, u.reshape(b.horizon, b.agents).T.ravel()])

    # Each bounded quantity is affine in U: its gradient rows are differences of rollouts.
    base = outputs(np.zeros(n))
    rows = np.array([outputs(np.eye(n)[i]) - base for i in range(n)]).T
    out = rows @ U + base
    tol = 1e-6
    active_lo = np.flatnonzero(out <= lo + tol)
    active_hi = np.flatnonzero(out >= hi - tol)
    gradient = H @ U + g
    normals = np.vstack([-rows[active_lo], rows[active_hi]]).T  # gradient + normals·mu = 0, mu >= 0
    mu, *_ = np.linalg.lstsq(normals, -gradient, rcond=None) if normals.size else (np.zeros(0),)
    stationarity = np.abs(gradient + (normals @ mu if normals.size else 0)).max() / max(1.0, np.abs(g).max())
    return out, stationarity, mu, active_lo.size + active_hi.size


@pytest.mark.parametrize("kind", KINDS)
def test_bounded_plan_respects_active_bounds_and_is_optimal(kind: str) -> None:
    b = random_bundle(kind, seed=7)
    mpc = TactileMPC(b)
    agents = mpc.agents
    mpc.bounds = MPCBounds((1.5,) * agents, (0.15,) * agents, (39.9,) * agents, (60.0,) * agents)
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(6):
        f, _, v = random_state(mpc, rng)
        f *= 10.0
        p = rng.uniform(40.0, 40.2, agents)
        v = np.clip(v, -0.1, 0.1)
        free = mpc.plan_full(f, p, v)
        plan = mpc.plan_full(f, p, v, bounded=True)
        no = agents * mpc.horizon
        lo, hi = mpc.output_bounds  # the bounds in the output layout [openings, velocities, accelerations]
        free_out = np.concatenate(
            [free.openings_mm.ravel(), free.velocities_mm_s.ravel(), free.accelerations_mm_s2.ravel()]
        )
        if ((free_out < lo) | (free_out > hi)).any():
            assert plan.paths == (OSQP,)
            out, stationarity, mu, active = kkt_residual(b, f, p, v, plan, lo, hi)
            assert active > 0
            commanded = plan.openings_mm.ravel()  # what the grippers get: inside the opening bounds, exactly
            assert (commanded >= lo[:no]).all() and (commanded <= hi[:no]).all()
            assert (out >= lo - 1e-7).all() and (out <= hi + 1e-7).all()  # the plan's own dynamics
            np.testing.assert_allclose(out[:no], commanded, atol=1e-7)
            assert stationarity < 1e-6
            assert (mu > -1e-6 * max(1.0, np.abs(mu).max())).all()
            checked += 1
        else:
            assert plan.paths == (CLOSED_FORM,)
    assert checked >= 3


@pytest.mark.parametrize("kind", KINDS)
def test_closed_form_is_used_when_no_bound_is_active(kind: str) -> None:
    mpc = TactileMPC(random_bundle(kind, seed=9, a_max=1e4, v_max=1e3, p_min=0.0, p_max=500.0))
    rng = np.random.default_rng(10)
    f, p, v = random_state(mpc, rng, batch=16)
    bounded = mpc.plan(f, p, v, bounded=True)
    assert mpc.last_paths == (CLOSED_FORM,) * 16
    assert np.array_equal(bounded, mpc.plan(f, p, v))


@pytest.mark.parametrize("kind", KINDS)
def test_batch_shapes_and_batch_equals_single_calls(kind: str) -> None:
    mpc = TactileMPC(random_bundle(kind, seed=11, v_max=0.5))
    rng = np.random.default_rng(12)
    f, p, v = random_state(mpc, rng, batch=5)
    v[:2] = 0.0
    f[:2] = 0.0  # at rest: nothing to do, no bound active
    v[2:] = np.array([8.0, -8.0, 6.0])[:, None]  # faster than v_max: the bound is active
    out = mpc.plan(f, p, v)
    assert out.shape == (5, mpc.agents, mpc.horizon)
    for i in range(5):
        np.testing.assert_allclose(out[i], mpc.plan(f[i], p[i], v[i]), atol=1e-12)
    bounded = mpc.plan_full(f, p, v, bounded=True)
    assert bounded.openings_mm.shape == bounded.velocities_mm_s.shape == (5, mpc.agents, mpc.horizon)
    assert bounded.paths[:2] == (CLOSED_FORM, CLOSED_FORM) and OSQP in bounded.paths[2:]
    for i in range(5):
        single = mpc.plan_full(f[i], p[i], v[i], bounded=True)
        np.testing.assert_allclose(bounded.openings_mm[i], single.openings_mm, atol=1e-7)
        assert single.openings_mm.shape == (mpc.agents, mpc.horizon)
        assert (np.abs(single.velocities_mm_s) <= 0.5 + 1e-3).all()


def test_two_agents_without_coupling_plan_like_two_single_agents() -> None:
    two = random_bundle("two-agent", seed=13)
    two = dataclasses.replace(two, C_f=np.zeros_like(two.C_f), alpha=0.0)
    single = dataclasses.replace(
        init_weights("single"), A_f=two.A_f, L_q=two.L_q, a_max=None, v_max=None, p_min=None, p_max=None
    )
    joint, alone = TactileMPC(two), TactileMPC(single)
    rng = np.random.default_rng(14)
    f, p, v = random_state(joint, rng)
    plan = joint.plan(f, p, v)
    for i in range(2):
        np.testing.assert_allclose(plan[i], alone.plan(f[i : i + 1], p[i : i + 1], v[i : i + 1])[0], atol=1e-9)
    # ... and with coupling the plans differ (the test above could not pass by accident)
    coupled = TactileMPC(random_bundle("two-agent", seed=13)).plan(f, p, v)
    assert np.abs(coupled - plan).max() > 1e-3


def test_gripper_limits_and_weight_bounds_intersect_tighter_wins() -> None:
    bundle = dataclasses.replace(init_weights("two-agent"), p_min=3.0, p_max=85.0)  # a_max 100, v_max 20
    mpc = TactileMPC(bundle)
    limits = [GripperLimits(5.0, 80.0, 150.0, 50.0), GripperLimits(2.0, 90.0, 10.0, 50.0)]
    bounds = mpc.apply_gripper_limits(limits)
    assert bounds == MPCBounds((100.0, 100.0), (20.0, 10.0), (5.0, 3.0), (80.0, 85.0))
    assert mpc.bounds == bounds
    mpc.bounds = MPCBounds.none(2)  # looser than the weights: the weights' bounds still hold
    assert mpc.bounds == mpc.weight_bounds
    with pytest.raises(ConfigError, match="agent 1 are empty"):
        mpc.apply_gripper_limits([GripperLimits(86.0, 120.0, 10.0, 50.0), limits[1]])
    single = TactileMPC(init_weights("single"))
    assert single.apply_gripper_limits(limits).p_min_mm == (5.0,)  # one agent, several grippers: tightest


def test_bounded_plan_keeps_openings_inside_bounds_from_an_infeasible_state() -> None:
    mpc = TactileMPC(init_weights("single"))
    mpc.apply_gripper_limits([GripperLimits(30.0, 85.0, 10.0, 50.0)])
    f = np.zeros((1, mpc.embedding_size))
    f[0, 0] = -1.0  # wants to close
    plan = mpc.plan_full(f, np.array([30.5]), np.array([-25.0]), bounded=True)  # too fast to stop in time
    assert plan.paths[0] in (OSQP_RELAXED, RECOVERY)
    assert (plan.openings_mm >= 30.0).all()
    assert (np.abs(plan.accelerations_mm_s2) <= 100.0 + 1e-3).all()


def test_demo_bundle_closes_to_the_contact_target_and_holds() -> None:
    """The initial weights make a sensible controller: on a plant whose contact level rises once the
    fingers touch, the loop closes, stops at the target level, and holds there."""
    for kind in KINDS:
        mpc = TactileMPC(init_weights(kind))
        na = mpc.agents
        touch = np.array([40.0, 42.0])[:na]
        p, v = touch + 5.0, np.zeros(na)
        level_per_mm, target = 1.4, 1.0
        for _ in range(150):
            f = np.zeros((na, mpc.embedding_size))
            f[:, 0] = level_per_mm * np.maximum(0.0, touch - p) - target
            command = mpc.plan(f, p, v, bounded=True)[:, 0]
            v, p = (command - p) / mpc.dt, command
        np.testing.assert_allclose(p, touch - target / level_per_mm, atol=0.02)
        assert np.abs(v).max() < 0.05


@pytest.mark.parametrize("change", [{"A_f": np.full(20, 1e200)}, {"dt": 1e300}, {"P": 1e308}], ids=["A_f", "dt", "P"])
def test_weights_whose_qp_overflows_are_refused_not_planned_with(change) -> None:
    """Finite but absurd weights would give inf/NaN gains and plans: refused when the MPC is built."""
    bundle = dataclasses.replace(init_weights("two-agent"), source="weights file W.npz", **change)
    with pytest.raises(ConfigError, match=r"^weights file W\.npz: the MPC built from these weights overflows"):
        TactileMPC(bundle)


def test_bad_inputs_are_usage_errors() -> None:
    mpc = TactileMPC(init_weights("two-agent"))
    f, p, v = np.zeros((2, 20)), np.full(2, 40.0), np.zeros(2)
    with pytest.raises(UsageError, match="shape"):
        mpc.plan(np.zeros((2, 19)), p, v)
    with pytest.raises(UsageError, match="must both have shape"):
        mpc.plan(f, np.full(3, 40.0), v)
    with pytest.raises(UsageError, match="NaN"):
        mpc.plan(f, np.array([40.0, np.nan]), v)
    with pytest.raises(UsageError, match="unknown MPC solver"):
        mpc.plan_full(f, p, v, solver="cvx")  # type: ignore[arg-type]


def test_load_mpc_reads_a_weights_file(tmp_path) -> None:
    path = save_weights(tmp_path / "w.npz", init_weights("two-agent"))
    mpc = load_mpc(path)
    assert (mpc.agents, mpc.horizon, mpc.embedding_size, mpc.dt) == (2, 15, 20, 0.1)
    with pytest.raises(ConfigError, match="does not exist"):
        load_mpc(tmp_path / "missing.npz")
