"""The MPC's formulation, computed once per weights: the joint model, the condensed QP and the compact gains.

The embedding enters the QP only through z = Dᵀ·Q_ff·f (one number per agent), so a plan is `[z, v, p] @ W`;
`compact_gains` derives W and everything the bounded solve needs (`qp.py`) from the weights alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gripkit.control.bundle.contents import WeightsBundle


def condense(A: np.ndarray, B: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """T = [A; A²; …; A^N] and block lower-triangular S[i][j] = A^{i−j}·B, so X_1..N = S·U + T·X_0."""
    n, m = B.shape
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(A @ powers[-1])
    T = np.vstack(powers[1:])
    S = np.zeros((horizon * n, horizon * m))
    for i in range(horizon):
        for j in range(i + 1):
            S[i * n : (i + 1) * n, j * m : (j + 1) * m] = powers[i - j] @ B
    return T, S


@dataclass(frozen=True)
class Gains:
    """The matrices of one bundle's MPC (shapes in `TactileMPC.__init__`); the inverses are H's."""

    R: np.ndarray
    W: np.ndarray
    W_free: np.ndarray
    W_q: np.ndarray
    H: np.ndarray
    out_U: np.ndarray
    K: np.ndarray
    H_inv: np.ndarray
    H_inv_At: np.ndarray
    M_active: np.ndarray
    """A·H⁻¹·Aᵀ (A = out_U) for the exact active-set solve."""


def joint_model(b: WeightsBundle) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B and Q of the joint system, literally as in the reference."""
    M, na, dt = b.embedding_size, b.agents, b.dt
    n = M + 2
    A0 = np.eye(n)
    A0[:M, M + 1] = b.A_f
    A0[M, M + 1] = dt
    B0 = np.zeros((n, 1))
    B0[M, 0] = 0.5 * dt * dt
    B0[M + 1, 0] = dt

    def cost_block(L: np.ndarray) -> np.ndarray:
        Qb = np.zeros((n, n))
        Qb[:M, :M] = L @ L.T + b.eps * np.eye(M)
        Qb[M + 1, M + 1] = b.Q_v
        return Qb

    Q0 = cost_block(b.L_q)
    if na == 1:
        return A0, B0, Q0
    C = np.zeros((n, n))
    C[:M, M + 1] = b.C_f
    A = np.block([[A0, C], [C, A0]])
    B = np.block([[B0, np.zeros_like(B0)], [np.zeros_like(B0), B0]])
    Qc = cost_block(b.L_qc)
    Q = np.block([[Q0, b.alpha * Qc], [b.alpha * Qc.T, Q0]])
    return A, B, Q


def compact_gains(b: WeightsBundle) -> Gains:
    """Precompute, once per weights, every matrix a plan needs.

    The condensed QP is built as in the reference (T, S, Q̄, H = 2(Q_a I + SᵀQ̄S) + eps I, g = 2SᵀQ̄T·X_0).
    The embedding block of A is the identity and Q has no f–(p, v) coupling, so f_k = f_0 + D·s_k with
    s_k the per-agent sums of v_0..v_{k−1} and D[:, j] the effect of agent j's velocity on all embeddings.
    Hence g's dependence on f_0 is 2·Y·(Dᵀ·Q_ff·f_0) with Y = Σ_k w_k (∂s_k/∂U)ᵀ: the plan sees f_0 only
    through z = Dᵀ·Q_ff·f_0, one number per agent, and the per-call product shrinks to [z, v, p] @ W.
    """
    M, na, N = b.embedding_size, b.agents, b.horizon
    n = M + 2
    nx = na * n
    A, B, Q = joint_model(b)
    T, S = condense(A, B, N)
    weights = np.ones(N)
    weights[-1] = b.P

    def times_qbar(X: np.ndarray) -> np.ndarray:
        """Q̄·X with Q̄ = blockdiag(Q, …, Q, P·Q), block by block (Q̄ itself has (N·2(M+2))² entries)."""
        return (weights[:, None, None] * (Q @ X.reshape(N, nx, -1))).reshape(X.shape)

    H = 2 * (b.Q_a * np.eye(na * N) + S.T @ times_qbar(S)) + b.eps * np.eye(na * N)
    F = 2 * S.T @ times_qbar(T)  # g = F·X_0
    chol = np.linalg.cholesky(H)

    def solve_h(rhs: np.ndarray) -> np.ndarray:
        return np.linalg.solve(chol.T, np.linalg.solve(chol, rhs))

    G = -solve_h(F)  # U* = G·X_0

    f_cols = np.concatenate([np.arange(i * n, i * n + M) for i in range(na)])
    p_cols = np.array([i * n + M for i in range(na)])
    v_cols = p_cols + 1
    # Output rows, agent-major: openings, velocities (k = 1..N) and accelerations (k = 0..N-1).
    p_rows = np.array([k * nx + i * n + M for i in range(na) for k in range(N)])
    v_rows = p_rows + 1
    a_idx = np.array([k * na + i for i in range(na) for k in range(N)])
    out_U = np.vstack([S[p_rows], S[v_rows], np.eye(na * N)[a_idx]])
    out_T = np.vstack([T[p_rows], T[v_rows], np.zeros((na * N, nx))])

    # z = Dᵀ Q_ff f, and the f-part of g is 2·Y·z.
    D = np.zeros((na * M, na))
    for j in range(na):
        for i in range(na):
            D[i * M : (i + 1) * M, j] = b.A_f if i == j else b.C_f
    Q_ff = Q[np.ix_(f_cols, f_cols)]
    R = Q_ff @ D
    Sv = S[v_rows].reshape(na, N, na * N)  # ∂v_{k+1}/∂U per agent
    dsum_dU = np.zeros((N, na, na * N))  # ∂s_k/∂U for k = 1..N (s_k = v_0 + … + v_{k-1})
    for k in range(1, N):
        dsum_dU[k] = dsum_dU[k - 1] + Sv[:, k - 1]
    Y = np.einsum("k,kan->na", weights, dsum_dU)
    Gz = -solve_h(2 * Y)

    def rows(x_cols: np.ndarray, G_part: np.ndarray) -> np.ndarray:
        return (out_U @ G_part + out_T[:, x_cols]).T

    W = np.vstack([(out_U @ Gz).T, rows(v_cols, G[:, v_cols]), rows(p_cols, G[:, p_cols])])
    W_free = np.vstack([np.zeros((na, out_T.shape[0])), out_T[:, v_cols].T, out_T[:, p_cols].T])
    W_q = np.vstack([2 * Y.T, F[:, v_cols].T, F[:, p_cols].T])
    K = np.zeros((na * N, nx))
    K[:, f_cols] = W[:na, : na * N].T @ R.T
    K[:, v_cols] = W[na : 2 * na, : na * N].T
    K[:, p_cols] = W[2 * na :, : na * N].T
    H_inv = np.linalg.inv(H)
    H_inv_At = H_inv @ out_U.T
    M_active = out_U @ H_inv_At
    return Gains(
        R=R, W=W, W_free=W_free, W_q=W_q, H=H, out_U=out_U, K=K, H_inv=H_inv, H_inv_At=H_inv_At, M_active=M_active
    )
