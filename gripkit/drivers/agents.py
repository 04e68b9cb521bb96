"""Agent 1 and agent 2: the fixed order of a rig's two grippers and two sensors.

Training fixes which physical gripper and sensor is agent 1 (a learned controller's weights are per agent),
so the rig file, the simulated rig and every tuple of a `Rig` count agents from here: index 0 is agent 1.
"""

from __future__ import annotations

from gripkit.errors import UsageError

AGENTS = (1, 2)


def agent_index(agent: int, what: str = "agent") -> int:
    """Where `agent` sits in a rig's tuples; `UsageError` for anything but 1 or 2."""
    if agent not in AGENTS:
        raise UsageError(f"{what} must be 1 or 2, got {agent!r}")
    return agent - 1


def gripper_name(agent: int) -> str:
    """The name a rig gives agent `agent`'s gripper in messages and records."""
    return f"agent {agent} gripper"


def rig_file_section(agent: int) -> str:
    """The rig file's table for agent `agent` (`[agent1.gripper]`, `[agent1.sensor]`)."""
    return f"agent{agent}"
