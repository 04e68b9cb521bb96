"""The lift between grasp and sub-trials: slip needs the object held against gravity, and the authors lift it
with their arms. A rig file's `[lift]` table says how this rig does it:

    [lift]
    mode = "command"                     # "prompt" (the default): the operator lifts and presses Enter;
    lift_command = "ur-move lift"        # "command": run these (exit 0 = done); "none": nothing to do
    lower_command = "ur-move lower"
    timeout_s = 30

The simulated rig needs none: its world lifts the object once the grasp carries its weight.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from gripkit.errors import ConfigError, DeviceError
from gripkit.params import param, read_table

MAX_TIMEOUT_S = 600.0


class LiftMode(StrEnum):
    PROMPT = "prompt"
    COMMAND = "command"
    NONE = "none"


@dataclass(frozen=True)
class LiftConfig:
    mode: LiftMode = param(LiftMode.PROMPT, "prompt: the operator lifts and presses Enter; command: run the "
                           "commands; none: nothing to do.", choices=tuple(m.value for m in LiftMode))
    lift_command: str | None = param(None, "Lifts the held object (exit 0: done).", optional=True)
    lower_command: str | None = param(None, "Lowers it back onto its support.", optional=True)
    timeout_s: float = param(30.0, "A command not done by then has failed.", unit="s", low=0, high=MAX_TIMEOUT_S,
                             low_open=True)


def parse_lift(table: dict[str, Any], source: Path) -> LiftConfig:
    """The rig file's `[lift]` table, every key checked; errors name the file and the key."""
    values = asdict(replace(LiftConfig(), **read_table(LiftConfig, table, str(source), "lift.")))
    mode = LiftMode(values["mode"])
    commands = {}
    for key in ("lift_command", "lower_command"):
        value = values[key]
        if mode is LiftMode.COMMAND and value is None:
            raise ConfigError(f"{source}: lift.mode = 'command' needs lift.{key}")
        if value is not None:
            try:
                shlex.split(value)
            except ValueError as exc:
                raise ConfigError(f"{source}: lift.{key} {value!r} cannot be split into words ({exc})") from None
        commands[key] = value
    return LiftConfig(mode, commands["lift_command"], commands["lower_command"], values["timeout_s"])


class LiftStep:
    """Lifts and lowers the held object as the rig file says; a failed step is a one-line `DeviceError` (the
    collection keeps the trial as interrupted and puts the grippers in the safe state)."""

    def __init__(self, config: LiftConfig, *, ask: Callable[[str], object] | None = None,
                 run: Callable[..., subprocess.CompletedProcess[str]] = subprocess.run) -> None:
        self.config = config
        self._ask = ask or input
        self._run = run

    def check_usable(self, interactive: bool) -> None:
        """Refuse a prompt nobody can answer before anything moves."""
        if self.config.mode is LiftMode.PROMPT and not interactive:
            raise ConfigError("the rig file's lift.mode is 'prompt' (the operator lifts the object), but stdin is "
                              "not a terminal; run collect in a terminal or set lift.mode = 'command'")

    def lift(self) -> None:
        self._step("lift", self.config.lift_command, "Lift the held object clear of its support, then press Enter")

    def lower(self) -> None:
        self._step("lower", self.config.lower_command, "Lower the object back onto its support, then press Enter")

    def _step(self, what: str, command: str | None, question: str) -> None:
        if self.config.mode is LiftMode.NONE:
            return
        if self.config.mode is LiftMode.PROMPT:
            sys.stderr.write(f"gripkit: {question}\n")
            sys.stderr.flush()
            try:
                self._ask("")
            except EOFError:
                raise DeviceError(f"no answer to the {what} prompt (stdin closed)") from None
            return
        if command is None:  # parse_lift requires both in command mode
            raise DeviceError(f"lift.mode is 'command' but no {what}_command is set")
        self._command(what, command)

    def _command(self, what: str, command: str) -> None:
        timeout = self.config.timeout_s
        try:
            done = self._run(shlex.split(command), capture_output=True, text=True, timeout=timeout, check=False)
        except FileNotFoundError:
            raise DeviceError(f"{what} command {command!r}: program not found") from None
        except subprocess.TimeoutExpired:
            raise DeviceError(f"{what} command {command!r} did not finish within {timeout:g} s") from None
        if done.returncode != 0:
            said = (done.stderr or done.stdout or "").strip().splitlines()
            tail = f": {said[-1]}" if said else ""
            raise DeviceError(f"{what} command {command!r} exited {done.returncode}{tail}")
