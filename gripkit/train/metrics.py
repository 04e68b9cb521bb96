"""Validation error of the terminal prediction (mm), beside two baselines fitted on the training rows.

Baselines: *constant target* predicts each agent's mean training target whatever it sees; *constant
displacement* predicts the current opening plus each agent's mean training displacement (target − opening).
The second is the one to beat: the layer's output is itself the current opening plus a learned displacement.
Errors are shown overall, per material and per agent; the verdict compares the model with the better of
the two baselines overall and on each material, and names where it is not better. Torch-free: `gripkit
weights info` prints a bundle's metrics and verdict with `summary_lines` and `verdict`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from gripkit.train.samples import SampleSet


def _errors(predicted: np.ndarray, target: np.ndarray) -> dict[str, float]:
    diff = np.asarray(predicted, float) - np.asarray(target, float)
    return {"mae_mm": float(np.mean(np.abs(diff))), "rmse_mm": float(np.sqrt(np.mean(diff**2)))}


def baselines(train: SampleSet, val: SampleSet) -> dict[str, np.ndarray]:
    """The two baselines' terminal predictions for the validation rows, (n, agents)."""
    mean_target = train.target_mm.mean(axis=0)
    mean_displacement = (train.target_mm - train.opening_mm).mean(axis=0)
    return {
        "constant_target": np.broadcast_to(mean_target, val.target_mm.shape),
        "constant_displacement": val.opening_mm + mean_displacement,
    }


def report(val: SampleSet, terminal_mm: np.ndarray, reference: dict[str, np.ndarray]) -> dict:
    """Errors overall, per agent and per material, for the model and each baseline (JSON-ready)."""
    predictions = {"model": np.asarray(terminal_mm, float), **reference}
    out: dict = {"rows": len(val), "overall": {}, "per_agent": {}, "per_material": {}}
    for name, pred in predictions.items():
        out["overall"][name] = _errors(pred, val.target_mm)
        out["per_agent"][name] = {
            f"agent {i + 1}": _errors(pred[:, i], val.target_mm[:, i]) for i in range(val.agents)
        }
        out["per_material"][name] = {
            str(m): _errors(pred[val.material == m], val.target_mm[val.material == m])
            for m in sorted(set(val.material.tolist()))
        }
    return out


BASELINES = ("constant_target", "constant_displacement")
NAMES = ("model", *BASELINES)


class Outcome(Enum):
    BETTER = "better"
    """The model's error is below the better baseline's."""
    NOT_BETTER = "not better"


@dataclass(frozen=True)
class Judgement:
    """The model against the better baseline on one scope ("overall" or a material)."""

    scope: str
    model_mm: float
    baseline: str
    baseline_mm: float

    @property
    def outcome(self) -> Outcome:
        return Outcome.BETTER if self.model_mm < self.baseline_mm else Outcome.NOT_BETTER

    @property
    def ratio(self) -> float:
        return self.model_mm / self.baseline_mm if self.baseline_mm > 0 else float("inf")

    def to_json(self) -> dict[str, Any]:
        return {"scope": self.scope, "model_mae_mm": self.model_mm, "better_baseline": self.baseline,
                "baseline_mae_mm": self.baseline_mm, "ratio": self.ratio, "outcome": self.outcome.value}


@dataclass(frozen=True)
class Verdict:
    overall: Judgement
    materials: tuple[Judgement, ...]

    @property
    def failing(self) -> list[Judgement]:
        return [j for j in (self.overall, *self.materials) if j.outcome is Outcome.NOT_BETTER]

    @property
    def outcome(self) -> Outcome:
        return Outcome.NOT_BETTER if self.failing else Outcome.BETTER

    def line(self) -> str:
        """One line for a person: how the model compares overall and on how many materials."""
        o = self.overall
        better = sum(1 for j in self.materials if j.outcome is Outcome.BETTER)
        head = "better" if o.outcome is Outcome.BETTER else "NOT better"
        return (
            f"verdict: {head} than the better baseline overall ({o.model_mm:.3f} against {o.baseline_mm:.3f} mm "
            f"{_short(o.baseline)}, {o.ratio:.2f}x), and on {better} of {len(self.materials)} material(s)"
        )

    def warning(self) -> str | None:
        """One line naming every scope where the model is not better (None if it is better everywhere)."""
        failing = self.failing
        if not failing:
            return None
        where = "; ".join(
            f"{j.scope} {j.model_mm:.3f} against {j.baseline_mm:.3f} mm {_short(j.baseline)}" for j in failing
        )
        return f"the model is not better than the better naive baseline: {where}"

    def to_json(self) -> dict[str, Any]:
        return {"outcome": self.outcome.value, "overall": self.overall.to_json(),
                "materials": [j.to_json() for j in self.materials],
                "not_better": [j.scope for j in self.failing]}


def _short(name: str) -> str:
    return name.replace("_", " ")


def _judge(scope: str, values: dict[str, dict[str, float]]) -> Judgement:
    best = min(BASELINES, key=lambda n: values[n]["mae_mm"])
    return Judgement(scope, float(values["model"]["mae_mm"]), best, float(values[best]["mae_mm"]))


def verdict(metrics: dict) -> Verdict:
    """The model against the better baseline, overall and on each validated material (MAE)."""
    overall = _judge("overall", metrics["overall"])
    per = metrics["per_material"]
    materials = tuple(_judge(m, {n: per[n][m] for n in NAMES}) for m in per["model"])
    return Verdict(overall, materials)


def summary_lines(metrics: dict) -> list[str]:
    """The table a person reads: MAE per material and overall, model beside both baselines and the ratio to
    the better one."""
    header = f"{'validation (MAE mm)':<24}" + "".join(f"{n:>23}" for n in NAMES) + f"{'model / better':>16}"
    lines = [header]
    rows = [("overall", metrics["overall"])]
    rows += [(m, {n: metrics["per_material"][n][m] for n in NAMES}) for m in metrics["per_material"]["model"]]
    rows += [(a, {n: metrics["per_agent"][n][a] for n in NAMES}) for a in metrics["per_agent"]["model"]]
    for label, values in rows:
        ratio = _judge(label, values).ratio
        lines.append(f"{label:<24}" + "".join(f"{values[n]['mae_mm']:>23.3f}" for n in NAMES) + f"{ratio:>16.2f}")
    return lines
