"""The MPC layer in torch: the closed form of the unconstrained condensed QP, differentiable end to end.

Built from the same matrices as the runtime (`gripkit.control.mpc.controller`): the joint A, B, Q of the reference
(`joint_model`), the lifted T and S (`condense`), Q̄ = blockdiag(Q, …, Q, P·Q), H = 2(Q_a I + SᵀQ̄S) + eps I
and g = 2SᵀQ̄T·X_0. Unconstrained, U* = −H⁻¹g exactly, so training solves one small linear system per
batch instead of running an iterative QP (the public code's qpth constraints are vacuous anyway).

The joint cost must stay PSD at every step, not only at export: α is parameterised as
α = ALPHA_MARGIN · tanh(a) / max(1, λ_max(W0⁻¹·Wc)), with W0 = L_q L_qᵀ + eps I and Wc = L_qc L_qcᵀ + eps I, so
that W0 ± α·Wc ⪰ 0 and Q_v(1 ± α) ≥ 0 hold for every value of the free parameter a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from gripkit.control.paper import PAPER_CONSTANTS

INIT_A_F = 0.01
INIT_L_Q = 10.0
ALPHA_MARGIN = 0.99
"""|α| stays this fraction inside the PSD bound, so rounding can never make the exported cost indefinite."""


@dataclass(frozen=True)
class MPCConstants:
    """The fixed (not learned) part of the layer: Table I of the paper by default."""

    agents: int = 2
    embedding_size: int = int(PAPER_CONSTANTS["M"])
    horizon: int = int(PAPER_CONSTANTS["N"])
    dt: float = float(PAPER_CONSTANTS["dt"])
    P: float = float(PAPER_CONSTANTS["P"])
    Q_v: float = float(PAPER_CONSTANTS["Q_v"])
    Q_a: float = float(PAPER_CONSTANTS["Q_a"])
    eps: float = float(PAPER_CONSTANTS["eps"])


class MPCLayer(nn.Module):
    """Learns A_f, L_q (and for two agents C_f, L_qc, α, shared by both agents); maps (f, p, v) to the
    predicted openings p_1..p_N of each agent, shape (B, agents, N)."""

    def __init__(self, constants: MPCConstants, *, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.constants = constants
        M = constants.embedding_size

        def randn(*shape: int) -> torch.Tensor:
            return torch.randn(*shape, generator=generator)

        # Scaled so that an embedding of unit size moves the plan by a fraction of a mm against Q_v = 200: with
        # L_q ~ 0.1·I the velocity cost dominates and the plan starts insensitive to f (~1e-5 mm per unit).
        self.A_f = nn.Parameter(INIT_A_F * randn(M))
        self.L_q = nn.Parameter(INIT_L_Q * torch.eye(M) + 0.1 * randn(M, M))
        if constants.agents == 2:
            self.C_f = nn.Parameter(0.1 * INIT_A_F * randn(M))
            self.L_qc = nn.Parameter(INIT_L_Q * torch.eye(M) + 0.1 * randn(M, M))
            self.alpha_free = nn.Parameter(torch.zeros(()))

    # ------------------------------------------------------------------ the learned matrices
    def alpha(self) -> torch.Tensor:
        """The coupling α, inside the PSD bound by construction (see the module docstring)."""
        return self.alpha_bound() * torch.tanh(self.alpha_free)

    def alpha_bound(self) -> torch.Tensor:
        """ALPHA_MARGIN / max(1, λ_max(W0⁻¹·Wc)): the largest |α| the parameterisation reaches."""
        M, eps = self.constants.embedding_size, self.constants.eps
        eye = torch.eye(M, dtype=self.L_q.dtype)
        W0 = self.L_q @ self.L_q.T + eps * eye
        Wc = self.L_qc @ self.L_qc.T + eps * eye
        chol = torch.linalg.cholesky(W0)
        half = torch.linalg.solve_triangular(chol, Wc, upper=False)
        sym = torch.linalg.solve_triangular(chol, half.T, upper=False)  # L⁻¹ Wc L⁻ᵀ, same spectrum as W0⁻¹Wc
        lam = torch.linalg.eigvalsh(0.5 * (sym + sym.T)).max()
        return ALPHA_MARGIN / torch.clamp(lam, min=1.0)

    def joint_model(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A, B and Q of the joint system, term for term as `gripkit.control.mpc.gains.joint_model`."""
        c = self.constants
        M, dt, dtype = c.embedding_size, c.dt, self.A_f.dtype
        n = M + 2
        A0 = torch.eye(n, dtype=dtype)
        A0 = A0.index_put((torch.arange(M), torch.full((M,), M + 1)), self.A_f)
        A0[M, M + 1] = dt
        B0 = torch.zeros(n, 1, dtype=dtype)
        B0[M, 0] = 0.5 * dt * dt
        B0[M + 1, 0] = dt

        def cost_block(L: torch.Tensor) -> torch.Tensor:
            top = L @ L.T + c.eps * torch.eye(M, dtype=dtype)
            tail = torch.zeros(2, 2, dtype=dtype)
            tail[1, 1] = c.Q_v
            return torch.block_diag(top, tail)

        Q0 = cost_block(self.L_q)
        if c.agents == 1:
            return A0, B0, Q0
        C = torch.zeros(n, n, dtype=dtype).index_put((torch.arange(M), torch.full((M,), M + 1)), self.C_f)
        A = torch.cat([torch.cat([A0, C], 1), torch.cat([C, A0], 1)], 0)
        B = torch.block_diag(B0, B0)
        aQc = self.alpha() * cost_block(self.L_qc)
        Q = torch.cat([torch.cat([Q0, aQc], 1), torch.cat([aQc.T, Q0], 1)], 0)
        return A, B, Q

    def gains(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(K, out_rows): openings = X_0 @ Kᵀ with K = out_rows·(T − S·H⁻¹·F), rows agent-major (agent, k)."""
        c = self.constants
        na, N, M = c.agents, c.horizon, c.embedding_size
        n = M + 2
        nx = na * n
        A, B, Q = self.joint_model()
        powers = [torch.eye(nx, dtype=A.dtype)]
        for _ in range(N):
            powers.append(A @ powers[-1])
        T = torch.cat(powers[1:], 0)  # (N·nx, nx)
        AB = [p @ B for p in powers[:N]]  # A^j·B
        zero = torch.zeros_like(B)
        S = torch.cat([torch.cat([AB[i - j] if j <= i else zero for j in range(N)], 1) for i in range(N)], 0)
        weights = torch.ones(N, dtype=A.dtype)
        weights[-1] = c.P

        def times_qbar(X: torch.Tensor) -> torch.Tensor:
            return (weights[:, None, None] * (Q @ X.reshape(N, nx, -1))).reshape(X.shape)

        eye = torch.eye(na * N, dtype=A.dtype)
        H = 2 * (c.Q_a * eye + S.T @ times_qbar(S)) + c.eps * eye
        F = 2 * S.T @ times_qbar(T)
        G = -torch.linalg.solve(H, F)  # U* = G·X_0
        rows = torch.tensor([k * nx + i * n + M for i in range(na) for k in range(N)])
        K = T[rows] + S[rows] @ G
        return K, rows

    def forward(self, f: torch.Tensor, p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """f (B, agents, M), p and v (B, agents) in mm and mm/s → openings (B, agents, N) in mm."""
        c = self.constants
        K, _ = self.gains()
        X0 = torch.cat([f, p.unsqueeze(-1), v.unsqueeze(-1)], dim=-1).reshape(f.shape[0], -1).to(K.dtype)
        return (X0 @ K.T).reshape(f.shape[0], c.agents, c.horizon)

    # ------------------------------------------------------------------ export
    def arrays(self) -> dict[str, np.ndarray | float]:
        """The learned parameters as the weights bundle stores them (float64; α its effective value)."""
        with torch.no_grad():
            out: dict[str, np.ndarray | float] = {
                "A_f": self.A_f.detach().double().numpy().copy(),
                "L_q": self.L_q.detach().double().numpy().copy(),
            }
            if self.constants.agents == 2:
                out["C_f"] = self.C_f.detach().double().numpy().copy()
                out["L_qc"] = self.L_qc.detach().double().numpy().copy()
                out["alpha"] = float(self.alpha().double())
            return out

    def load_arrays(self, arrays: dict[str, np.ndarray | float]) -> None:
        """Set the parameters from bundle arrays (α inverted through the parameterisation; tests use it)."""
        with torch.no_grad():
            for name in ("A_f", "L_q", "C_f", "L_qc"):
                if name in arrays:
                    getattr(self, name).copy_(torch.as_tensor(np.asarray(arrays[name]), dtype=self.A_f.dtype))
            if self.constants.agents == 2:
                bound = float(self.alpha_bound())
                ratio = float(arrays["alpha"]) / bound
                if not abs(ratio) < 1.0:
                    raise ValueError(f"alpha {arrays['alpha']} is outside the layer's PSD bound {bound:.6g}")
                self.alpha_free.fill_(float(np.arctanh(ratio)))
