"""The torch MPC layer against the runtime's `TactileMPC`, its gradients, and the PSD guarantee on α."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the training extra (torch) is not installed")

from gripkit.control.bundle.checks import check_bundle  # noqa: E402
from gripkit.control.bundle.demo_weights import init_weights  # noqa: E402
from gripkit.control.mpc.controller import TactileMPC  # noqa: E402
from gripkit.train.layer import MPCConstants, MPCLayer  # noqa: E402
from gripkit.train.model import paper_loss  # noqa: E402


def random_layer(agents: int, seed: int, *, M: int = 20, N: int = 15, alpha_free: float = 0.7) -> MPCLayer:
    g = torch.Generator().manual_seed(seed)
    layer = MPCLayer(MPCConstants(agents=agents, embedding_size=M, horizon=N), generator=g).double()
    with torch.no_grad():
        layer.A_f.copy_(0.3 * torch.randn(M, generator=g, dtype=torch.float64))
        layer.L_q.copy_(0.5 * torch.randn(M, M, generator=g, dtype=torch.float64))
        if agents == 2:
            layer.C_f.copy_(0.1 * torch.randn(M, generator=g, dtype=torch.float64))
            layer.L_qc.copy_(0.5 * torch.randn(M, M, generator=g, dtype=torch.float64))
            layer.alpha_free.fill_(alpha_free)
    return layer


def runtime_mpc(layer: MPCLayer) -> TactileMPC:
    kind = "two-agent" if layer.constants.agents == 2 else "single"
    c = layer.constants
    bundle = dataclasses.replace(
        init_weights(kind), horizon=c.horizon, dt=c.dt, a_max=None, v_max=None, **layer.arrays()
    )
    return TactileMPC(bundle)


@pytest.mark.parametrize("agents", [1, 2])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_layer_equals_the_runtime_plan_in_float64(agents: int, seed: int) -> None:
    layer = random_layer(agents, seed)
    mpc = runtime_mpc(layer)
    rng = np.random.default_rng(seed)
    f = rng.normal(size=(7, agents, 20))
    p = rng.uniform(5, 80, size=(7, agents))
    v = rng.normal(scale=3, size=(7, agents))
    expected = mpc.plan(f, p, v)
    got = layer(torch.from_numpy(f), torch.from_numpy(p), torch.from_numpy(v)).detach().numpy()
    assert got.shape == (7, agents, 15)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_the_opening_enters_with_coefficient_one() -> None:
    """The layer learns a displacement: shifting every p by d shifts every predicted opening by d."""
    layer = random_layer(2, 3)
    f, v = torch.randn(4, 2, 20, dtype=torch.float64), torch.randn(4, 2, dtype=torch.float64)
    p = torch.full((4, 2), 30.0, dtype=torch.float64)
    shifted = layer(f, p + 2.5, v) - layer(f, p, v)
    np.testing.assert_allclose(shifted.detach().numpy(), 2.5, atol=1e-9)


@pytest.mark.parametrize("agents", [1, 2])
def test_gradients_pass_gradcheck(agents: int) -> None:
    layer = random_layer(agents, 4, M=3, N=4)
    f = torch.randn(2, agents, 3, dtype=torch.float64, requires_grad=True)
    p = torch.rand(2, agents, dtype=torch.float64) * 40
    v = torch.randn(2, agents, dtype=torch.float64)
    target = torch.full((2, agents), 20.0, dtype=torch.float64)
    params = [f, *layer.parameters()]

    def functional(*tensors: torch.Tensor) -> torch.Tensor:
        names = [name for name, _ in layer.named_parameters()]
        return paper_loss(
            torch.func.functional_call(layer, dict(zip(names, tensors[1:], strict=True)), (tensors[0], p, v)), target
        )

    inputs = tuple(t.detach().clone().requires_grad_(True) for t in params)
    assert torch.autograd.gradcheck(functional, inputs, eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("alpha_free", [-50.0, -1.0, 0.0, 0.3, 50.0])
def test_alpha_keeps_the_joint_cost_psd_for_any_free_value(alpha_free: float) -> None:
    layer = random_layer(2, 5, alpha_free=alpha_free)
    with torch.no_grad():
        layer.L_qc.mul_(10.0)  # a coupling far larger than the own cost: the bound is what holds it
    bundle = dataclasses.replace(init_weights("two-agent"), a_max=None, v_max=None, **layer.arrays())
    check_bundle(bundle, "trained")  # refuses an indefinite Q0 ± α·Qc
    assert abs(bundle.alpha) < 1.0


def test_load_arrays_round_trips() -> None:
    layer = random_layer(2, 6)
    other = MPCLayer(MPCConstants(agents=2)).double()
    other.load_arrays(layer.arrays())
    for name, value in layer.arrays().items():
        np.testing.assert_allclose(other.arrays()[name], value, atol=1e-12)
