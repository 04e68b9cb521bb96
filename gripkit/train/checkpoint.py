"""The run's checkpoint: written atomically after every epoch, read with `weights_only=True`, refused if it
belongs to another run.

A checkpoint holds the trainable parameters (never a frozen backbone: that comes from its own file), the
best epoch's parameters so far (early stopping exports those), the optimiser and scheduler state, the
dropout generator's state and the run's fingerprint: the configuration, the training data hash and the
split. `--resume` continues only a run with the same fingerprint. Only the last epoch's file is kept (each
holds everything a resume needs): a run of 200 epochs does not leave 200 files.
"""

from __future__ import annotations

import io
import re
from pathlib import Path
from typing import Any

import torch

from gripkit.errors import DataError, UsageError, one_line
from gripkit.files.atomic import write_bytes, write_failed

NAME = re.compile(r"^epoch_(\d{4,})\.pt$")


def saved_epochs(folder: Path) -> list[int]:
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if (m := NAME.match(p.name)))


def save(folder: Path, epoch: int, state: dict[str, Any]) -> Path:
    """Write epoch `epoch` (temporary file, fsync, rename): a kill or a full disk leaves the last one whole."""
    final = folder / f"epoch_{epoch:04d}.pt"
    buffer = io.BytesIO()
    torch.save(state, buffer)  # in memory first: torch's writer reports a failed write as a RuntimeError
    try:
        folder.mkdir(exist_ok=True)
        write_bytes(final, buffer.getvalue(), overwrite=True)
        for older in saved_epochs(folder):
            if older != epoch:
                (folder / f"epoch_{older:04d}.pt").unlink(missing_ok=True)
    except (OSError, DataError) as exc:
        kept = saved_epochs(folder)
        last = f"; epoch {kept[-1]}'s checkpoint is intact (resuming continues from it)" if kept else ""
        failed = exc if isinstance(exc, DataError) else write_failed(final, exc)
        raise DataError(f"{failed}{last}", settings=("resuming",) if kept else ()) from None
    return final


def load_latest(folder: Path, fingerprint: dict[str, Any]) -> dict[str, Any]:
    """The newest readable checkpoint of this run; `UsageError` if there is none or it is another run's."""
    epochs = saved_epochs(folder)
    if not epochs:
        raise UsageError(f"the run to resume: no checkpoint in {folder} (no epoch had finished: nothing to continue)",
                         settings=("the run to resume",))
    path = folder / f"epoch_{epochs[-1]:04d}.pt"
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch.load raises many types for a damaged file
        raise DataError(f"the run to resume: checkpoint {path} cannot be read ({one_line(exc)})",
                        settings=("the run to resume",)) from None
    theirs = state.get("fingerprint") if isinstance(state, dict) else None
    if theirs != fingerprint:
        key = next((k for k in fingerprint if not isinstance(theirs, dict) or theirs.get(k) != fingerprint[k]), "?")
        what = {"data_hash": "training data", "split": "split", "config": "settings"}.get(key, key)
        raise UsageError(f"the run to resume: {path} belongs to another run (its {what} differs): nothing was changed",
                         settings=("the run to resume",))
    return state
