"""The rig a dataset was recorded on, as dataset.json's "rig" (`Rig.describe()`): the checks a writer makes
on it, the identity of each agent (gripper model and serial, sensor serial and frame size), and how a rig
differs from the recorded one (a resume and `gripkit replay --on-rig` must run on the same rig)."""

from __future__ import annotations

from typing import Any

from gripkit.errors import DataError


def check_rig(rig: Any) -> None:
    """The writer records the bi-manual rig: its description must list two agents."""
    agents = rig.get("agents") if isinstance(rig, dict) else None
    if not isinstance(agents, list) or len(agents) != 2 or not all(isinstance(a, dict) for a in agents):
        raise DataError("the rig description must list two agents (Rig.describe())")


def agent_count(rig: Any) -> int | None:
    """How many agents a recorded rig lists, if one or two (None for anything else)."""
    agents = rig.get("agents") if isinstance(rig, dict) else None
    return len(agents) if isinstance(agents, list) and len(agents) in (1, 2) else None


def table_or_empty(value: Any) -> dict[str, Any]:
    """A JSON object of the metadata, or {} where a hand edit left something else (readers show it as missing)."""
    return value if isinstance(value, dict) else {}


def identity(agent: Any) -> dict[str, Any]:
    """What must not change between the runs of one dataset: models, serials, frame size."""
    agent = table_or_empty(agent)
    gripper, sensor = table_or_empty(agent.get("gripper")), table_or_empty(agent.get("sensor"))
    return {
        "gripper_model": gripper.get("model"),
        "gripper_serial": gripper.get("serial"),
        "sensor_serial": sensor.get("serial"),
        "sensor_frame_size": sensor.get("frame_size"),
    }


def rig_difference(recorded: Any, current: dict[str, Any]) -> str | None:
    """How `current` differs from the recorded rig (models, serials, frame sizes, agent order), or None."""
    recorded = recorded if isinstance(recorded, dict) else {}
    old_agents = recorded.get("agents") if isinstance(recorded.get("agents"), list) else []
    old = [identity(a) for a in old_agents]
    new = [identity(a) for a in current["agents"]]
    if bool(recorded.get("simulated")) != bool(current.get("simulated")):
        kinds = {True: "simulated", False: "real"}
        return (
            f"the dataset was recorded on a {kinds[bool(recorded.get('simulated'))]} rig, "
            f"this one is {kinds[bool(current.get('simulated'))]}"
        )
    if len(old) != 2:
        return f"the dataset's rig lists {len(old)} agents, not 2"
    if old != new and old == new[::-1]:
        return "agent order differs: agents 1 and 2 are swapped (check the rig file's agent order)"
    for agent, (was, now) in enumerate(zip(old, new, strict=True), start=1):
        for key in was:
            if was[key] != now[key]:
                what = key.replace("_", " ")
                return f"agent {agent} {what} is {now[key]!r} here, {was[key]!r} in the dataset"
    return None


def mm_per_count(rig: Any, agents: int) -> tuple[float | None, ...]:
    """Each agent's gripper count in mm as the recorded rig describes it (its model's stroke over its calibrated
    counts), the 2F-85's nominal where the description lacks them (formats 1 and 2, hand-edited files); None for a
    gripper of an unknown model."""
    from gripkit.dataset.labels import NOMINAL_MM_PER_COUNT
    from gripkit.drivers.robotiq.bus import DEFAULT_MODEL
    from gripkit.drivers.robotiq.codec import PROFILES

    listed = table_or_empty(rig).get("agents")
    listed = listed if isinstance(listed, list) else []
    counts: list[float | None] = []
    for index in range(agents):
        gripper = table_or_empty(table_or_empty(listed[index] if index < len(listed) else None).get("gripper"))
        calibration = table_or_empty(gripper.get("calibration"))
        profile = PROFILES.get(str(gripper.get("model", DEFAULT_MODEL)).upper())
        ends = (calibration.get("counts_open"), calibration.get("counts_closed"))
        if profile is None:
            counts.append(None)
        elif all(isinstance(e, int) and not isinstance(e, bool) for e in ends) and 0 <= ends[0] < ends[1] <= 255:
            counts.append(profile.stroke_mm / (ends[1] - ends[0]))
        else:
            counts.append(NOMINAL_MM_PER_COUNT * profile.stroke_mm / 85.0)
    return tuple(counts)
