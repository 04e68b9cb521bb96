"""`gripkit weights ...`: write a demo weights bundle, or show what a weights file holds.

`weights init` writes a complete, valid but untrained bundle (the paper's MPC constants and a hand-built
contact encoder, see `gripkit.control.bundle.demo_weights.init_weights`); `weights info` checks a file as the
controller would (loads it, builds its MPC and runs its encoder once) and prints its model card and array
shapes.
"""

from __future__ import annotations

from pathlib import Path

import typer

from gripkit import params
from gripkit.control.defaults import DEMO_SEED, WEIGHTS_KIND

weights_app = typer.Typer(help="Create and inspect controller weights files (.npz).", no_args_is_help=True)


CARD_DETAILS = ("validation", "config", "split", "verdict")
"""Model-card entries too long for one line: validation is printed as a table with its verdict, the others are
in the file."""


def _split_rule(card: dict) -> str:
    split = card.get("split")
    return str(split.get("rule")) if isinstance(split, dict) else "unknown"


def register(app: typer.Typer) -> None:
    """Add the `weights` group to the root app."""
    app.add_typer(weights_app, name="weights")


@weights_app.command("init")
def weights_init(
    kind: str = params.option(WEIGHTS_KIND, "--kind", given_default=...),
    out: Path = typer.Option(..., "--out", help="Weights file to write (.npz)."),
    seed: int = params.option(DEMO_SEED),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --out."),
) -> None:
    """Write a demo weights bundle: the paper's MPC constants and a contact encoder; not trained."""
    from gripkit.commands._outputs import check_output_file
    from gripkit.control.bundle.demo_weights import init_weights
    from gripkit.control.bundle.weights import save_weights

    params.check_flag(DEMO_SEED, seed)
    params.check_flag(WEIGHTS_KIND, kind, "--kind")
    check_output_file(out, "--out", force=force, suffix=".npz")
    path = save_weights(out, init_weights(kind, seed=seed))
    typer.echo(f"wrote {kind} weights to {path}")


@weights_app.command("info")
def weights_info(
    path: Path = typer.Argument(..., help="Weights file (.npz)."),
    json_output: bool = typer.Option(False, "--json", help="Print what it holds as one JSON object."),
) -> None:
    """Check a weights file as the controller would (load, build its MPC and encoder), print what it holds."""
    import json

    import numpy as np

    from gripkit.control.bundle.contents import BOUNDS
    from gripkit.control.bundle.weights import load_weights
    from gripkit.control.encoder import TactileEncoder
    from gripkit.control.mpc.controller import TactileMPC

    bundle = load_weights(path)
    TactileMPC(bundle)  # refuses weights whose QP cannot be built, as run-controller and replay would
    TactileEncoder.from_bundle(bundle)  # and an encoder that onnxruntime cannot run on a frame
    if json_output:
        typer.echo(json.dumps(_info_json(path, bundle), ensure_ascii=False, allow_nan=False))
        return
    typer.echo(f"{path}: {bundle.kind} weights, M={bundle.embedding_size}, N={bundle.horizon}, dt={bundle.dt:g} s")
    typer.echo("model card:")
    for key, value in bundle.model_card.items():
        if key not in CARD_DETAILS:
            typer.echo(f"  {key}: {json.dumps(value, ensure_ascii=False)}")
    validation = bundle.model_card.get("validation")
    if isinstance(validation, dict):
        _print_validation(validation, bundle.model_card)
    typer.echo(
        f"cost: P={bundle.P:g} Q_v={bundle.Q_v:g} Q_a={bundle.Q_a:g} eps={bundle.eps:g}"
        + (f" alpha={bundle.alpha:g}" if bundle.alpha is not None else "")
    )
    bounds = {name: getattr(bundle, name) for name in BOUNDS if getattr(bundle, name) is not None}
    typer.echo("bounds: " + (", ".join(f"{k}={v:g}" for k, v in bounds.items()) or "none"))
    typer.echo("arrays:")
    arrays = {"A_f": bundle.A_f, "L_q": bundle.L_q, "C_f": bundle.C_f, "L_qc": bundle.L_qc}
    for name, arr in arrays.items():
        if arr is not None:
            typer.echo(f"  {name}: {tuple(np.shape(arr))}")
    height, width = bundle.image_size
    typer.echo(
        f"  encoder_onnx: {len(bundle.encoder_onnx)} bytes, input {height}x{width}, "
        f"normalise mean {list(bundle.norm_mean)} std {list(bundle.norm_std)}"
    )


def _print_validation(validation: dict, card: dict) -> None:
    """The card's validation table and the verdict training printed (recomputed from the same metrics, so a
    card written before verdicts existed gets one too); a warning line when the model is not better."""
    import logging

    from gripkit.train.metrics import summary_lines, verdict

    try:
        lines, judged = summary_lines(validation), verdict(validation)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        typer.echo("validation: (the card's validation metrics are not in gripkit's layout)")
        return
    typer.echo(f"validation ({validation.get('rows', '?')} samples, split {_split_rule(card)}):")
    for line in lines:
        typer.echo(f"  {line}")
    typer.echo(f"  {judged.line()}")
    warning = judged.warning()
    if warning is not None:
        logging.getLogger("gripkit.weights").warning(warning)


def _info_json(path: Path, bundle) -> dict:  # noqa: ANN001 - WeightsBundle
    """What `weights info` prints, as data: the card whole, the cost, the bounds and the arrays' shapes."""
    import numpy as np

    from gripkit.control.bundle.weights import BOUNDS
    from gripkit.files.jsonsafe import finite_or_null

    arrays = {"A_f": bundle.A_f, "L_q": bundle.L_q, "C_f": bundle.C_f, "L_qc": bundle.L_qc}
    judged = None
    validation = bundle.model_card.get("validation")
    if isinstance(validation, dict):
        from gripkit.train.metrics import verdict

        try:
            judged = finite_or_null(verdict(validation).to_json())
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            judged = None
    return {
        "verdict": judged,
        "path": str(path), "kind": bundle.kind, "embedding_size": bundle.embedding_size, "horizon": bundle.horizon,
        "dt_s": bundle.dt, "model_card": finite_or_null(bundle.model_card),
        "cost": {"P": bundle.P, "Q_v": bundle.Q_v, "Q_a": bundle.Q_a, "eps": bundle.eps, "alpha": bundle.alpha},
        "bounds": {name: getattr(bundle, name) for name in BOUNDS if getattr(bundle, name) is not None},
        "arrays": {name: list(np.shape(arr)) for name, arr in arrays.items() if arr is not None},
        "encoder": {"onnx_bytes": len(bundle.encoder_onnx), "input_hw": list(bundle.image_size),
                    "norm_mean": list(bundle.norm_mean), "norm_std": list(bundle.norm_std)},
    }
