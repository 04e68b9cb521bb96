"""What an evaluation will run: checked names, checked weights, and one spec per run.

Runs are ordered run index first, then object, then controller, so a batch cut short by Ctrl-C has covered
every cell about equally. Run k of an object has the same seed (so the same variation) for every controller:
the controllers are compared on the same draws.
"""

from __future__ import annotations

import difflib
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from gripkit.control.bundle.shipped import weights_label
from gripkit.control.defaults import CONTROLLERS, GRASP_TIMEOUT, HOLD, LEARNED, ControllerKind
from gripkit.errors import ConfigError, UsageError
from gripkit.evaluate.defaults import JOBS, RUNS, SEED
from gripkit.evaluate.runs import RunSpec
from gripkit.params import check_group, field_of
from gripkit.sim.latency import FRAME_LATENCY_MS
from gripkit.sim.variation import VaryPart

WEIGHTS_FILES = {kind: f"the {kind} weights file" for kind in LEARNED}
"""How an error names the weights file of each learned controller (`commands/_flags.py` has their flags)."""


@dataclass(frozen=True, kw_only=True)
class Settings:
    """One evaluation, checked on construction; its numbers are declared once (`evaluate.defaults`, the loop's
    `control.defaults`, `sim.latency`) and `gripkit evaluate`'s options are built from the same specs."""

    objects: tuple[str, ...]
    controllers: tuple[ControllerKind, ...]
    parts: frozenset[VaryPart]
    weights: dict[ControllerKind, str | None]
    """Weights file per learned controller asked for; None: the untrained `weights init` bundle, built in the run
    (what the library falls back to; `gripkit evaluate` always names a file, the shipped demo weights by default)."""
    runs: int = field_of(RUNS)
    seed: int = field_of(SEED)
    hold_s: float = field_of(HOLD)
    grasp_timeout_s: float = field_of(GRASP_TIMEOUT)
    jobs: int = field_of(JOBS)
    frame_latency_ms: float = field_of(FRAME_LATENCY_MS)
    """How long after exposure the simulated sensors' frames reach the controller."""
    plan_box: bool = True
    """Learned plans stay near first touch (`LoopSettings.plan_box_mm`); False: bounded by the limits alone."""
    catalog_path: str | None = None
    """A lab's own objects beside the packaged ones."""
    logs_dir: str | None = None
    """Each run's tick log goes into this folder (`RunSpec.log_name`); None: no logs."""

    def __post_init__(self) -> None:
        check_group(self, lambda name: f"evaluation setting {name}")  # the command checks its flags before

    def to_json(self) -> dict[str, Any]:
        return {
            "objects": list(self.objects), "controllers": list(self.controllers), "runs": self.runs,
            "seed": self.seed, "vary": sorted(p.value for p in self.parts), "hold_s": self.hold_s,
            "grasp_timeout_s": self.grasp_timeout_s, "jobs": self.jobs, "frame_latency_ms": self.frame_latency_ms,
            "plan_box": self.plan_box, "catalog": self.catalog_path,
            "weights": {k: v if v is not None else "untrained (gripkit weights init)"
                        for k, v in self.weights.items()},
        }

    def describe(self) -> list[str]:
        """A few lines for the markdown report."""
        weights = ", ".join(f"{k}: {weights_label(v) if v else 'untrained (gripkit weights init)'}"
                            for k, v in self.weights.items())
        vary = ", ".join(sorted(p.value for p in self.parts)) or "none (the catalog's fixed values)"
        return [
            f"Successes in {self.runs} simulated runs per cell (the paper's in 10 real trials in brackets): a stable "
            f"grasp, judged by the simulated world's ground truth, held {self.hold_s:g} s without drop, damage or "
            f"slip; no stable grasp by then within {self.grasp_timeout_s:g} s of the hand-over is a failure.",
            f"Seed {self.seed}; varied per run: {vary}; frames reach the controller "
            + (f"{self.frame_latency_ms:g} ms after exposure." if self.frame_latency_ms else "at exposure.")
            + (f" Weights: {weights}." if weights else "")
            + (" Learned plans are bounded by the grippers' limits only (no box around first touch)."
               if not self.plan_box else " Learned plans stay within the box around first touch."),
        ]


def parse_names(text: str, valid: Sequence[str], what: str) -> tuple[str, ...]:
    """A comma-separated list of names, each one of `valid`; an unknown one is named with its near matches."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError(f"no {what}s given; valid {what}s: {', '.join(valid)}", settings=(f"{what}s given",))
    for name in names:
        if name not in valid:
            near = difflib.get_close_matches(name, valid, n=3, cutoff=0.5)
            hint = f"; did you mean {' or '.join(near)}?" if near else ""
            raise UsageError(f"unknown {what} {name!r}{hint} (valid {what}s: {', '.join(valid)})")
    if len(set(names)) != len(names):
        raise UsageError(f"the {what}s given name one {what} twice: {text}", settings=(f"{what}s given",))
    return names


def parse_controllers(text: str) -> tuple[ControllerKind, ...]:
    """The kinds a comma-separated list names (parsed here once: the runs carry the enum)."""
    return tuple(ControllerKind(name) for name in parse_names(text, CONTROLLERS, "controller"))


def check_weights(
    controllers: Sequence[ControllerKind], paths: dict[ControllerKind, Path | None]
) -> dict[ControllerKind, str | None]:
    """Each learned controller's weights file, loaded and checked to be of its kind (before anything runs)."""
    from gripkit.control.bundle.weights import load_weights

    chosen: dict[ControllerKind, str | None] = {}
    for kind in LEARNED:
        path = paths.get(kind)
        if path is not None:
            bundle = load_weights(path)
            if bundle.kind != kind:
                other = WEIGHTS_FILES.get(bundle.kind)
                raise ConfigError(
                    f"{WEIGHTS_FILES[kind]} {path} holds {bundle.kind} weights; the {kind} controller needs "
                    f"{kind} weights" + (f"; give them as {other}" if other else ""),
                    settings=(WEIGHTS_FILES[kind], *([other] if other else [])),
                )
        if kind in controllers:
            chosen[kind] = None if path is None else str(path)
    return chosen


def run_seed(base: int, object_name: str, index: int) -> int:
    """The seed of run `index` of an object: the same for every controller."""
    return (base * 1_000_003 + zlib.crc32(object_name.encode()) + index * 7919) % 2**31


def make_specs(settings: Settings) -> list[RunSpec]:
    specs = [
        RunSpec(
            object_name=obj, controller=controller, index=index, seed=run_seed(settings.seed, obj, index),
            parts=settings.parts, hold_s=settings.hold_s, grasp_timeout_s=settings.grasp_timeout_s,
            weights_path=settings.weights.get(controller), frame_latency_s=settings.frame_latency_ms / 1000.0,
            plan_box=settings.plan_box, catalog_path=settings.catalog_path,
        )
        for index in range(settings.runs) for obj in settings.objects for controller in settings.controllers
    ]
    if settings.logs_dir is None:
        return specs
    return [replace(spec, log_path=str(Path(settings.logs_dir) / spec.log_name)) for spec in specs]
