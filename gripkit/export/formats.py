"""The formats `gripkit dataset export` writes (alone here: the CLI's options are built before anything loads)."""

from enum import StrEnum


class ExportFormat(StrEnum):
    LEROBOT = "lerobot"
    ROBOMIMIC = "robomimic"
