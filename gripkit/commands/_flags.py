"""What a user types for each setting or step a library error names: the one place the library's terms meet
the command line's flags. `gripkit.cli` writes them into an error's line (`with_flags`)."""

from __future__ import annotations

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
}
"""Setting or step, word for word as a library message names it -> the flag or command that sets or runs it."""


def with_flags(error: GripkitError) -> str:
    """The error's line with each named setting's flag beside its first mention: "... (--flag) ..."."""
    line = str(error)
    for setting in error.settings:
        flag = FLAGS.get(setting)
        at = line.find(setting)
        if flag is not None and at >= 0:
            end = at + len(setting)
            line = f"{line[:end]} ({flag}){line[end:]}"
    return line
