"""What a user types for each setting or step a library line names: the one place the library's terms meet
the command line's flags. `gripkit.cli` writes them into an error's line (`with_flags`) and its log lines, the
commands into the report lines they print (`add_flags`: doctor's checks, validation findings, notes), and
doctor writes a fix that is a gripkit step as the command line to copy (`command_line`)."""

from __future__ import annotations

import re

from gripkit.errors import GripkitError

FLAGS: dict[str, str] = {
    "initial_width_mm": "--initial-width",
    "start_width_mm": "--start-width",
    "the output folder": "--out",
    "another output folder": "--out",
    "resuming": "--resume",
    "without resuming": "no --resume",
    "replacing it": "--force",
    "when replacing": "--force",
    "replace it": "--force",
    "overwrite it": "--force",
    "replaying it off the rig": "without --on-rig",
    "the run to resume": "--resume",
    "the device cuda": "--device cuda",
    "the device cpu": "--device cpu",
    "the controller kind": "--kind",
    "augmentation": "--augment",
    "learning rate": "--lr",
    "backbone weights": "--backbone-weights",
    "a partial plot": "--partial",
    "a weights file": "--weights",
    "the dataset's validation": "`gripkit dataset validate`",
    "the target rule paper": "`gripkit train --target-rule paper`",
    "a rig file": "--rig RIG.toml",
    "the simulated rig": "--sim",
    "a rig draft": "`gripkit devices --write-rig FILE`",
    "lift the limits": "--no-limits",
    "a serial port": "--port PORT",
    "a TCP address": "--tcp HOST:PORT",
    "the device listing": "`gripkit devices`",
    "the given serial": "--serial",
    "the given model": "--model",
    "the given slave id": "--slave-id",
    "the backbone": "--backbone",
    "a smaller image size": "--image-px",
    "the encoder input difference": "--input difference",
    "the snapshot folder": "--snapshot",
    "the varied parts": "--vary",
    "the log file": "--log-file",
    "the LeRobot format": "--format lerobot",
    "the robomimic format": "--format robomimic",
    "a tick log": "`gripkit run-controller --log FILE`",
    "activate it": "`gripkit gripper activate`",
    "activating it with a reset": "`gripkit gripper activate --reset`",
    "calibrate it again": "`gripkit gripper calibrate`",
    "calibrate it again with empty jaws": "`gripkit gripper calibrate`",
    "calibrate the gripper": "`gripkit gripper calibrate`",
    "list the devices": "`gripkit devices`",
    "write the udev rules": "`gripkit setup udev`",
    "the rig draft's file": "--write-rig FILE",
    "calibrate it with empty jaws": "`gripkit gripper calibrate`",
    "lifting the limits": "--no-limits",
    "limits lifted": "--no-limits",
    "the given serial port": "--port",
    "the given TCP address": "--tcp",
    "config file": "--config",
    "write the rules elsewhere": "--out FILE",
    "the two-agent weights file": "--weights",
    "the single weights file": "--single-weights",
    "objects given": "--objects",
    "controllers given": "--controllers",
}
"""Setting or step, word for word as a library message names it -> the flag or command that sets or runs it."""


def with_flags(error: GripkitError) -> str:
    """The error's line with each named setting's flag beside its first mention: "... (--flag) ..."."""
    return add_flags(str(error), error.settings)


def add_flags(line: str, settings: tuple[str, ...]) -> str:
    """Any library line (an error's, a doctor check's, a validation report's) with each setting it names
    followed by its flag, once, at its first mention as whole words; a setting with no flag, or not in the line,
    adds nothing. Longer settings claim their words first, so "without resuming" is not read as "resuming"."""
    claimed: list[tuple[int, int, str]] = []
    for setting in sorted(dict.fromkeys(settings), key=len, reverse=True):
        flag = FLAGS.get(setting)
        if flag is None:
            continue
        for found in re.finditer(rf"(?<![\w-]){re.escape(setting)}(?![\w-])", line):
            if not any(start < found.end() and found.start() < end for start, end, _ in claimed):
                claimed.append((found.start(), found.end(), flag))
                break
    for _, end, flag in sorted(claimed, reverse=True):
        line = f"{line[:end]} ({flag}){line[end:]}"
    return line


def command_line(step: str, given: tuple[tuple[str, str], ...] = ()) -> str:
    """A step the library names (a key of `FLAGS` whose value is a `gripkit ...` command) given settings with
    their values, as the command line a user copies: ("calibrate the gripper", (("a serial port", "/dev/x"),))
    -> "gripkit gripper calibrate --port /dev/x". Each setting's flag is the first word of its `FLAGS` value."""
    import shlex  # a doctor fix, not every command's start

    words = [FLAGS[step].strip("`")]
    words += [f"{FLAGS[setting].split()[0]} {shlex.quote(value)}" for setting, value in given]
    return " ".join(words)
