"""A collection session: protocol and preset resolved, dataset opened or resumed, trials run, rig made safe.

After each trial an optional reviewer (the operator, on a real rig) keeps it, discards it or has it recorded
again, with a note, and may stop the session there. A discarded trial is never deleted: it stays on disk marked
"discarded" with its note. `trials` counts the trials kept, so a discarded or redone one is made up for.

Callable from Python (tests, notebooks) exactly as `gripkit collect` calls it.
"""

from __future__ import annotations

import secrets
import typing
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path

from gripkit.collect.plan import TrialPlan, check_plan, plan_trial
from gripkit.collect.runner import Lift, ProgressCallback, SlippageRunner, SlipProbe
from gripkit.collect.settings import SEED, TRIALS
from gripkit.dataset import DatasetWriter, check_destination, trial_folder_name
from gripkit.dataset.protocol import MaterialPreset, Protocol, get_material, load_materials, load_protocol
from gripkit.dataset.validate.contact import warn_about_sensors
from gripkit.drivers.base import Rig
from gripkit.guard import guarded


class Verdict(Enum):
    """The operator's word on a trial just recorded."""

    KEEP = "keep"
    DISCARD = "discard"
    """Marked discarded; the next trial is drawn afresh."""
    REDO = "redo"
    """Marked discarded, and the same trial (its widths, its first active agent) recorded again at once."""


@dataclass(frozen=True)
class Review:
    verdict: Verdict = Verdict.KEEP
    note: str | None = None
    """One line kept in trial.json."""


class Reviewer(typing.Protocol):
    """The operator (`gripkit.commands._review.TerminalReview`), or a script in a test."""

    def verdict(self, trial: str) -> Review:
        """Asked after each complete trial, with its name."""

    def go_on(self, next_trial: str) -> bool:
        """Asked before each further trial, with the name it will have; False ends the session there (the
        grippers go to the safe state as at any end)."""


@dataclass(frozen=True)
class CollectionRequest:
    """What the user asked for; widths given here override the material preset's nominal values."""

    material: str
    out: Path
    trials: int = TRIALS.default
    seed: int | None = SEED.default
    resume: bool = False
    initial_width_mm: float | None = None
    slip_opening_mm: float | None = None
    protocol_path: Path | None = None
    materials_path: Path | None = None
    sim_object: str | None = None
    """The simulated world's object where it is not the material's own (`collect --sim --object`)."""


@dataclass(frozen=True)
class CollectionResult:
    """The trials this session wrote (kept and discarded, in order), and the seed that reproduces their jitter."""

    trials: list[str]
    seed: int
    dataset: Path
    stopped: bool = False
    """The operator stopped the session before `trials` were kept."""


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
    review: Reviewer | None = None,
) -> CollectionResult:
    """Record until `request.trials` trials are kept (without `review`, every trial is); on any failure or Ctrl-C
    the grippers go to the rig's safe state. `prepared`: what `prepare(request)` returned, when the caller has
    already checked the request with it."""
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
    kept, stopped, again = 0, False, None
    on_disk = f"everything written in {request.out} is kept; continue it by resuming"
    # The grippers go safe first, then the writer gives the dataset's lock back, however the session ends.
    with writer, guarded(rig, "collection", where=lambda: runner.position, safe_at_end=True, note=on_disk,
                         note_settings=("resuming",)):
        while kept < request.trials and not stopped:
            number = writer.next_trial_number
            plan = _plan(number, writer.next_first_active_agent, seed, request, preset, protocol) if again is None \
                else replace(again, number=number)
            written.append(runner.run_trial(plan))
            if not preset.grasp_check:  # nothing confirmed the grasp: say now what validate will say
                warn_about_sensors(request.out / written[-1], request.material)
            said = review.verdict(written[-1]) if review is not None else Review()
            if said.verdict is not Verdict.KEEP or said.note:
                writer.judge_trial(written[-1], discarded=said.verdict is not Verdict.KEEP, note=said.note)
            kept += said.verdict is Verdict.KEEP
            again = plan if said.verdict is Verdict.REDO else None
            if review is not None and kept < request.trials:
                stopped = not review.go_on(trial_folder_name(writer.next_trial_number))
    return CollectionResult(trials=written, seed=seed, dataset=request.out, stopped=stopped)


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
