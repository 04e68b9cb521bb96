"""A collection session: protocol and preset resolved, dataset opened or resumed, trials run, rig made safe.

Callable from Python (tests, notebooks) exactly as `gripkit collect` calls it.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..drivers.base import Rig
from ..guard import guarded
from .dataset import DatasetWriter, check_destination
from .protocol import MaterialPreset, Protocol, get_material, load_materials, load_protocol
from .runner import Lift, ProgressCallback, SlippageRunner, SlipProbe, TrialPlan, check_plan, plan_trial
from .validate_contact import warn_about_sensors


@dataclass(frozen=True)
class CollectionRequest:
    """What the user asked for; widths given here override the material preset's nominal values."""

    material: str
    out: Path
    trials: int = 1
    seed: int | None = None
    resume: bool = False
    initial_width_mm: float | None = None
    slip_opening_mm: float | None = None
    protocol_path: Path | None = None
    materials_path: Path | None = None
    sim_object: str | None = None
    """The simulated world's object where it is not the material's own (`collect --sim --object`)."""


@dataclass(frozen=True)
class CollectionResult:
    """The trials this session wrote, and the seed that reproduces their jitter."""

    trials: list[str]
    seed: int
    dataset: Path


def prepare(request: CollectionRequest) -> tuple[Protocol, MaterialPreset]:
    """Load and check protocol, material and the dataset folder before any device is opened (bad input fails
    fast: an existing dataset without --resume, or one recorded with another protocol, is refused here)."""
    protocol = load_protocol(request.protocol_path)
    preset = get_material(request.material, load_materials(request.materials_path))
    check_destination(request.out, resume=request.resume, protocol=protocol)
    return protocol, preset


def run_collection(
    rig: Rig,
    request: CollectionRequest,
    *,
    progress: ProgressCallback | None = None,
    place_object: Callable[[], None] | None = None,
    lift: Lift | None = None,
    slip_probe: SlipProbe | None = None,
    prepared: tuple[Protocol, MaterialPreset] | None = None,
) -> CollectionResult:
    """Run `request.trials` trials on `rig`; on any failure or Ctrl-C the grippers go to the rig's safe state.
    `prepared`: what `prepare(request)` returned, when the caller has already checked the request with it."""
    protocol, preset = prepared or prepare(request)
    seed = request.seed if request.seed is not None else secrets.randbelow(2**31)
    # Widths and limits are checked on a dry plan before the dataset folder is touched.
    check_plan(rig, protocol, _plan(1, 1, seed, request, preset, protocol))
    rig.check_ready()
    if request.resume:
        writer = DatasetWriter.resume(request.out, rig=rig.describe(), protocol=protocol, clock=rig.clock)
    else:
        writer = DatasetWriter.create(request.out, rig=rig.describe(), protocol=protocol, clock=rig.clock)
    runner = SlippageRunner(rig, writer, protocol, progress=progress, place_object=place_object, lift=lift,
                            slip_probe=slip_probe)
    written: list[str] = []
    kept = f"everything written in {request.out} is kept (continue with --resume)"
    # The grippers go safe first, then the writer gives the dataset's lock back, however the session ends.
    with writer, guarded(rig, "collection", where=lambda: runner.position, safe_at_end=True, note=kept):
        for _ in range(request.trials):
            plan = _plan(writer.next_trial_number, writer.next_first_active_agent, seed, request, preset, protocol)
            written.append(runner.run_trial(plan))
            if not preset.grasp_check:  # nothing confirmed the grasp: say now what validate will say
                warn_about_sensors(request.out / written[-1], request.material)
    return CollectionResult(trials=written, seed=seed, dataset=request.out)


def _plan(
    number: int, first_active_agent: int, seed: int, request: CollectionRequest, preset: MaterialPreset,
    protocol: Protocol,
) -> TrialPlan:
    return plan_trial(
        number,
        seed=seed,
        material=request.material,
        preset=preset,
        protocol=protocol,
        first_active_agent=first_active_agent,
        initial_width_mm=request.initial_width_mm,
        slip_opening_mm=request.slip_opening_mm,
        sim_object=request.sim_object,
    )
