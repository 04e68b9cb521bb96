"""A trial's plan: its widths drawn from a seeded generator, and checked against both grippers' limits before
anything moves (`check_plan`), so a protocol or a width that would leave them is refused up front."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gripkit.dataset.protocol import EMPTY_MATERIAL, MaterialPreset, Protocol, sub_trial_active_agent
from gripkit.drivers.base import Rig
from gripkit.errors import ConfigError, LimitError


def draw_trial_widths(
    preset: MaterialPreset, protocol: Protocol, rng: np.random.Generator
) -> tuple[float, float]:
    """Draw one trial's (initial_width_mm, slip_opening_mm): the initial width nominal + U(-half, +half), the
    slippage opening nominal - U(0, half), only inward (the routine never opens past the measured opening to
    find it; the authors' code jittered it outward, past where the object falls).

    Refuses a preset whose slippage opening could be drawn at or below its initial width: the active gripper
    must always open from one to the other.
    """
    jitter = protocol.jitter
    gap = preset.slip_opening_mm - preset.initial_width_mm
    if preset.name != EMPTY_MATERIAL and gap <= jitter.initial_width_mm + jitter.slip_opening_mm:
        raise ConfigError(
            f"material {preset.name}: slip_opening_mm {preset.slip_opening_mm:g} must exceed initial_width_mm "
            f"{preset.initial_width_mm:g} by more than protocol {protocol.name}'s jitter "
            f"({jitter.initial_width_mm:g} + {jitter.slip_opening_mm:g} mm), or a trial could start at its "
            "slippage opening"
        )
    initial = preset.initial_width_mm + rng.uniform(-jitter.initial_width_mm, jitter.initial_width_mm)
    slip = preset.slip_opening_mm - rng.uniform(0.0, jitter.slip_opening_mm)
    return float(initial), float(slip)


@dataclass(frozen=True)
class TrialPlan:
    """Everything decided before a trial moves anything."""

    number: int
    seed: int
    material: str
    sim_object: str | None
    nominal_initial_width_mm: float
    nominal_slip_opening_mm: float
    initial_width_mm: float
    slip_opening_mm: float
    first_active_agent: int
    grasp_check: bool = True
    """Confirm contact on both grippers after the grasp (the material preset's `grasp_check`)."""

    @property
    def holds_object(self) -> bool:
        """An object is between the fingers: False for the `empty` baseline, whose trial places nothing, grasps
        nothing and lifts nothing, and whose sub-trials open the empty jaws instead of probing for slip."""
        return self.material != EMPTY_MATERIAL

    def active_agent(self, sub_trial: int) -> int:
        """Roles swap every sub-trial, starting from the trial's first active agent."""
        return sub_trial_active_agent(self.first_active_agent, sub_trial)


def plan_trial(
    number: int,
    *,
    seed: int,
    material: str,
    preset: MaterialPreset,
    protocol: Protocol,
    first_active_agent: int,
    initial_width_mm: float | None = None,
    slip_opening_mm: float | None = None,
    sim_object: str | None = None,
) -> TrialPlan:
    """Draw one trial's widths; the generator is seeded by (seed, trial number), so a trial's draw is reproducible."""
    nominal_initial = preset.initial_width_mm if initial_width_mm is None else initial_width_mm
    nominal_slip = preset.slip_opening_mm if slip_opening_mm is None else slip_opening_mm
    rng = np.random.default_rng([seed, number])
    initial, slip = draw_trial_widths(
        MaterialPreset(**{**preset.__dict__, "initial_width_mm": nominal_initial, "slip_opening_mm": nominal_slip}),
        protocol,
        rng,
    )
    return TrialPlan(
        number=number,
        seed=seed,
        material=material,
        sim_object=sim_object or preset.sim_object,
        nominal_initial_width_mm=nominal_initial,
        nominal_slip_opening_mm=nominal_slip,
        initial_width_mm=initial,
        slip_opening_mm=slip,
        first_active_agent=first_active_agent,
        grasp_check=preset.grasp_check,
    )


def check_plan(rig: Rig, protocol: Protocol, plan: TrialPlan) -> None:
    """Refuse, before anything moves, a plan or protocol that would leave either gripper's limits."""
    m = protocol.motion
    openings = {
        "initial width": plan.initial_width_mm,
        "slippage opening": plan.slip_opening_mm,
        "pre-grasp opening": pregrasp_opening_mm(rig, protocol, plan),
        "light-contact start": light_contact_start_mm(rig, protocol, plan),
    }
    if plan.material == EMPTY_MATERIAL:
        e = protocol.empty
        openings = {"empty start width": e.start_width_mm, "empty floor width": e.floor_width_mm}
    elif plan.slip_opening_mm <= plan.initial_width_mm:
        raise LimitError(
            f"slippage opening {plan.slip_opening_mm:.2f} mm must be larger than the initial width "
            f"{plan.initial_width_mm:.2f} mm (the active gripper opens from one to the other)"
        )
    elif m.stationary_relax_mm >= plan.slip_opening_mm - plan.initial_width_mm:
        raise LimitError(
            f"protocol stationary_relax_mm {m.stationary_relax_mm:g} mm would open a gripper past the slippage "
            f"opening before its sub-trial starts (initial {plan.initial_width_mm:.2f} mm, slippage "
            f"{plan.slip_opening_mm:.2f} mm)"
        )
    speeds = {"grasp": m.grasp_speed_mm_s, "step": m.step_speed_mm_s, "return": m.return_speed_mm_s}
    for gripper in rig.grippers:
        lim = gripper.limits
        for what, opening in openings.items():
            if not lim.min_opening_mm <= opening <= lim.max_opening_mm:
                raise LimitError(
                    f"{gripper.name}: {what} {opening:.2f} mm is outside its limits "
                    f"{lim.min_opening_mm:g}..{lim.max_opening_mm:g} mm"
                )
        for what, speed in speeds.items():
            if speed > lim.max_speed_mm_s:
                raise LimitError(
                    f"{gripper.name}: protocol {what} speed {speed:g} mm/s exceeds its limit "
                    f"{lim.max_speed_mm_s:g} mm/s"
                )
            if speed < gripper.min_speed_mm_s:
                raise LimitError(
                    f"{gripper.name}: protocol {what} speed {speed:g} mm/s is below the {gripper.model}'s "
                    f"minimum of {gripper.min_speed_mm_s:g} mm/s"
                )
        if m.force_pct > lim.max_force_pct:
            raise LimitError(
                f"{gripper.name}: protocol force {m.force_pct:g} % exceeds its limit {lim.max_force_pct:g} %"
            )


def pregrasp_opening_mm(rig: Rig, protocol: Protocol, plan: TrialPlan) -> float:
    """Both grippers open this far before the grasp, so the no-contact references see no contact."""
    limit = min(g.limits.max_opening_mm for g in rig.grippers)
    return min(limit, plan.slip_opening_mm + protocol.motion.pregrasp_margin_mm)


def light_contact_start_mm(rig: Rig, protocol: Protocol, plan: TrialPlan) -> float:
    """Where the grasp's count steps begin: the nominal slippage opening plus `light_contact_from_mm`, between
    the initial width and the pre-grasp opening."""
    start = plan.nominal_slip_opening_mm + protocol.supervision.light_contact_from_mm
    return max(plan.initial_width_mm, min(start, pregrasp_opening_mm(rig, protocol, plan)))
