"""A run's configuration as a TOML file: written into the run folder as run, read back by `train --config FILE`.

One flat table: the datasets and every setting of `TrainConfig` (a setting whose value is None is left out).
Reading checks every key against the declaration (`settings.py`): an unknown key, a wrong type or a value out
of range is one line naming the file and the key, never a silent default. Stdlib only.
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from gripkit.errors import UsageError
from gripkit.params import unknown_key
from gripkit.train.settings import TrainConfig, declared

DATASETS_KEY = "datasets"
MAX_BYTES = 64 * 1024
"""A configuration is a few dozen lines: a larger file (or /dev/zero) is not one."""
HEADER = "# gripkit train: the configuration this run was trained with.\n"


def config_text(config: TrainConfig, datasets: list[str], *, repeat_with: str = "") -> str:
    """The TOML text of `config` and its datasets (absolute paths, so the file works from any folder); its
    header says how to repeat the run if the caller says (the command: its command line)."""
    header = HEADER + (f"# Repeat it with: {repeat_with}\n" if repeat_with else "")
    lines = [header, f"{DATASETS_KEY} = [{', '.join(_toml(d) for d in datasets)}]"]
    for spec in declared():
        value = getattr(config, spec.name)
        if value is not None:
            lines.append(f"{spec.name} = {_toml(value)}")
    return "\n".join(lines) + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(str(value))  # a TOML basic string: JSON's escapes are TOML's


def read_config(path: Path) -> tuple[dict[str, Any], list[Path]]:
    """The settings a config file gives (only the keys it has) and its datasets; `UsageError` naming the key."""
    where = f"config file {path}"
    text = _read_text(path, where)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{where}: invalid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise UsageError(f"{where}: invalid TOML: nested too deep") from None
    kinds = {spec.name: spec for spec in declared()}
    values: dict[str, Any] = {}
    datasets: list[Path] = []
    for key, value in data.items():
        if key == DATASETS_KEY:
            if not (isinstance(value, list) and all(isinstance(d, str) and d for d in value)):
                raise UsageError(f"{where}: {DATASETS_KEY} must be a list of dataset paths, got {_short(value)}")
            datasets = [Path(d) for d in value]
            continue
        if key not in kinds:
            raise UsageError(unknown_key(where, "", key, [*kinds, DATASETS_KEY]))
        values[key] = kinds[key].check(value, f"{where}: {key}")
    return values, datasets


def _read_text(path: Path, where: str) -> str:
    """The file's text, refusing what is not a small regular file (a FIFO would hang, /dev/zero never ends)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise UsageError(f"{where}: no such file") from None
    except OSError as exc:
        raise UsageError(f"{where}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise UsageError(f"{where}: not a regular file")
    try:
        with open(path, "rb") as handle:
            raw = handle.read(MAX_BYTES + 1)
    except OSError as exc:
        raise UsageError(f"{where}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_BYTES:
        raise UsageError(f"{where}: larger than {MAX_BYTES // 1024} KB: not a training configuration")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UsageError(f"{where}: not UTF-8 text") from None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
