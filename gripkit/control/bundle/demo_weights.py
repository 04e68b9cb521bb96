"""The demo bundle: the paper's constants and a hand-built contact encoder, complete and valid but NOT trained.

`gripkit weights init`, the tests and the benches start from it; `init_weights` says what it does on the rig.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np

from gripkit.control.bundle.contents import KINDS, PAPER_CONSTANTS, WeightsBundle
from gripkit.control.bundle.demo_encoder import demo_encoder_onnx
from gripkit.control.defaults import DEMO_SEED, ControllerKind
from gripkit.errors import ConfigError, UsageError

DEMO_CONTACT_TARGET = 0.8
"""Contact level the demo controller holds: chroma deviation (percent) of a firm contact, see `init_weights`."""
DEMO_CONTACT_PER_MM = 0.5
"""The demo model's belief of how much the contact level rises per mm of closing once touching."""
DEMO_CONTACT_WEIGHT = 30000.0
"""L_q[0, 0]: weight of the contact error against Q_v = 200 on velocity (sets the approach speed)."""
DEMO_BOUNDS = {"a_max": 100.0, "v_max": 20.0}
"""mm/s² and mm/s; the openings are bounded at run time by the rig's stroke and safe minimum."""


def init_weights(
    kind: str, *, seed: int = DEMO_SEED.default, contact_target: float = DEMO_CONTACT_TARGET
) -> WeightsBundle:
    """A complete, valid bundle with the paper's constants and a hand-built demo encoder — NOT trained.

    MPC: P 5, Q_v 200, Q_a 1, M 20, N 15, eps 1e-4, dt 0.1 s, bounds `DEMO_BOUNDS` (no opening bounds:
    those come from the rig).
    Encoder (see `gripkit.control.bundle.demo_encoder.demo_encoder_onnx`): embedding component 1 is a contact level —
    the spatial spread of the image's chromaticity after a 32-px pooling that averages the markers away
    (0 on a uniform gel, rising with the coloured rims a pressed object makes) — minus `contact_target`.
    Components 2..M are seeded random projections of a coarse 5×5 colour map, carried for shape only.
    Dynamics: A_f[0] = −DEMO_CONTACT_PER_MM·dt (closing, v < 0, raises the contact level), all other
    A_f entries 0; L_q = diag(√DEMO_CONTACT_WEIGHT, 0, …): the cost sees only component 1, so the
    MPC closes until the contact level reaches the target and then holds (f₁ = 0, v = 0 is its rest
    point; a plan from there is the current opening). Two agents: C_f = 0.1·A_f (closing one gripper
    presses the object a little into the other), L_qc = L_q, α = 0.1 (Q0 ± α·Qc ⪰ 0 holds).
    Before touching, the model's belief that closing helps is wrong (nothing changes), so it keeps
    closing at a speed proportional to how far below target it is (≈ 3.4 mm/s on the simulated gel,
    ≈ 5.5 mm/s per unit of contact error); that is the intended demo behaviour.
    On the simulated rig it settles and holds 0.3–1 mm past first touch on rigid and medium objects
    (wood, hard rubber, PVC pipe, Pringles can, pepperoni stick); it squeezes soft objects that barely
    mark the gel much further (gel block ≈ 6 mm, foam: until the rig's safe minimum). Stable while the
    true contact level rises by less than ≈ 5 per mm (the model assumes 0.5).
    """
    if kind not in KINDS:
        raise ConfigError(f"init_weights: kind {kind!r} is not one of {', '.join(KINDS)}")
    if seed < 0:
        raise UsageError(f"init_weights: seed must be >= 0, got {seed}")
    c = PAPER_CONSTANTS
    M, dt = int(c["M"]), float(c["dt"])
    A_f = np.zeros(M)
    A_f[0] = -DEMO_CONTACT_PER_MM * dt
    L_q = np.zeros((M, M))
    L_q[0, 0] = math.sqrt(DEMO_CONTACT_WEIGHT)
    two = kind == ControllerKind.TWO_AGENT
    agents = ["agent 1", "agent 2"] if two else ["agent 1"]
    card = {
        "agent_order": agents,
        "sensor_serials": [],
        "image_size": [224, 224],
        "normalisation": {"mean": [0.0], "std": [0.2]},
        "training_data_hash": "none (untrained demo bundle)",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "notes": (
            f"gripkit init_weights(kind={kind!r}, seed={seed}, contact_target={contact_target:g}): a demo "
            "controller, not a trained one. Embedding 1 = chroma-spread contact level minus target; the MPC "
            "closes until the target is reached, then holds."
        ),
    }
    return WeightsBundle(
        kind=kind,
        dt=dt,
        horizon=int(c["N"]),
        Q_v=float(c["Q_v"]),
        Q_a=float(c["Q_a"]),
        P=float(c["P"]),
        eps=float(c["eps"]),
        A_f=A_f,
        L_q=L_q,
        C_f=0.1 * A_f if two else None,
        L_qc=L_q.copy() if two else None,
        alpha=0.1 if two else None,
        **DEMO_BOUNDS,
        encoder_onnx=demo_encoder_onnx(M, seed=seed, contact_target=contact_target),
        image_size=(224, 224),
        norm_mean=(0.0,),
        norm_std=(0.2,),
        model_card=card,
        source=f"init_weights({kind})",
    )
