"""A training run's folder: the bundle, the configuration as run, the log, the loss plot and the checkpoint.

    RUN/weights.npz      the bundle the runtime loads
    RUN/config.toml      the configuration as run (`train --config RUN/config.toml` repeats it)
    RUN/train.jsonl      one JSON line per epoch, and the result
    RUN/loss.png         the loss curves
    RUN/checkpoints/     the last epoch's checkpoint (it also holds the best epoch's weights)

One process trains in a folder at a time (an flock on RUN/.lock, released by kill -9 with the process).
`--force` trains the new run in a staging folder beside RUN (`.RUN.replacing`) and swaps it into place only
once it has finished: until then the old run is untouched, and a stopped or failed new run is removed.
Stdlib only.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from dataclasses import KW_ONLY, dataclass
from enum import Enum
from pathlib import Path

from gripkit.errors import DataError, UsageError
from gripkit.files.atomic import is_temporary
from gripkit.files.swap import occupied, replaced_path, restore_replaced, swap_into_place

WEIGHTS = "weights.npz"
CONFIG = "config.toml"
LOG = "train.jsonl"
PLOT = "loss.png"
CHECKPOINTS = "checkpoints"
LOCK = ".lock"
OURS = (WEIGHTS, CONFIG, LOG, PLOT, CHECKPOINTS, LOCK)


class RunState(Enum):
    NEW = "new"
    """Absent, or an empty folder."""
    UNFINISHED = "unfinished"
    """Its configuration is written, its bundle not (stopped, failed, or still training)."""
    FINISHED = "finished"
    """Its bundle is written."""
    FOREIGN = "foreign"
    """A folder holding files a run does not write: never replaced."""


def _member(name: str) -> property:
    """A run folder's file or folder `name`, as a path."""
    return property(lambda folder: folder.path / name, doc=f"The run's {name}.")


@dataclass(frozen=True)
class RunFolder:
    path: Path
    weights = _member(WEIGHTS)
    config = _member(CONFIG)
    log = _member(LOG)
    plot = _member(PLOT)
    checkpoints = _member(CHECKPOINTS)

    def state(self) -> RunState:
        if not self.path.is_dir():
            return RunState.NEW
        # a write in flight, or a killed one's leftover, is not part of the run
        names = {p.name for p in self.path.iterdir() if not is_temporary(p.name)}
        if names - set(OURS):
            return RunState.FOREIGN
        if self.weights.is_file():
            return RunState.FINISHED
        return RunState.UNFINISHED if names - {LOCK} else RunState.NEW


class _Lock:
    """An exclusive flock on FOLDER/.lock; `UsageError` if another process holds it."""

    def __init__(self, folder: Path, what: str) -> None:
        try:
            self._fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise DataError(f"{folder}: cannot write ({exc.strerror or exc})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise UsageError(f"{what} {folder}: another gripkit train is running in this folder",
                                 settings=(what,)) from None

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


ABANDON_SETTINGS = ("resuming",)
"""What `RunClaim.abandon`'s note names, for the command that adds it to its line."""


@dataclass
class RunClaim:
    """The folder a run writes in, held for the run: `finish()` once the bundle is written (with --force,
    the swap into place), `abandon()` on any stop or failure."""

    target: RunFolder
    work: RunFolder
    locks: list[_Lock]
    _: KW_ONLY
    created: bool
    """The run made the folder (a new one goes again if it stops before its first epoch)."""
    new: bool = True
    """A new run, not one resumed."""

    @property
    def replacing(self) -> bool:
        return self.work.path != self.target.path

    def finish(self) -> RunFolder:
        """The finished run in its place. With --force: the old run moved aside, the new one renamed in, the
        old one deleted; if the rename fails the old one goes back."""
        if self.replacing:
            try:
                swap_into_place(self.work.path, self.target.path)
            except OSError as exc:
                raise DataError(
                    f"cannot put the new run in place of {self.target.path}: {exc.strerror or exc}; the old run is "
                    f"untouched and the new one is in {self.work.path}"
                ) from None
        self._release()
        return self.target

    def abandon(self) -> str | None:
        """Leave what is worth keeping and say where (None: nothing to say). A run that would have replaced
        another is removed (the old one was never touched); a new run's checkpoint stays (resumable); a new
        run stopped before its first epoch leaves nothing."""
        self._release()
        if self.replacing:
            shutil.rmtree(self.work.path, ignore_errors=True)
            return f"the run in {self.target.path} is untouched (the new run that was to replace it is removed)"
        if _has_checkpoint(self.work):
            return f"its checkpoint in {self.work.checkpoints} is kept; continue it by resuming {self.work.path}"
        if self.created:
            shutil.rmtree(self.work.path, ignore_errors=True)
        elif self.new:  # an empty folder given as --out: back to empty
            for name in (CONFIG, LOG, PLOT, LOCK):
                with contextlib.suppress(OSError):
                    (self.work.path / name).unlink()
            with contextlib.suppress(OSError):
                self.work.checkpoints.rmdir()
        return None

    def _release(self) -> None:
        for lock in self.locks:
            lock.release()
        self.locks.clear()


def _has_checkpoint(folder: RunFolder) -> bool:
    return folder.checkpoints.is_dir() and any(p.suffix == ".pt" for p in folder.checkpoints.iterdir())


def _restore_stopped_swap(out: Path) -> None:
    """A --force run killed between its two renames: the run it replaced comes back. Not while the run that moved
    it aside still holds it (its lock went with the folder): that one is finishing, not stopped."""
    aside = replaced_path(out)
    if not aside.is_dir() or occupied(out):
        return
    _Lock(aside, "the output folder").release()  # refused, in one line, while that run holds it
    try:
        restore_replaced(out)
    except OSError as exc:
        raise DataError(f"the output folder {out}: cannot put back the run a stopped replacement had moved aside "
                        f"to {aside} ({exc.strerror or exc})", settings=("the output folder",)) from None


def claim_new(out: Path, *, force: bool) -> RunClaim:
    """The folder a new run trains in: OUT itself, or with `force` over an existing run a staging folder."""
    _restore_stopped_swap(out)
    if out.suffix.lower() == ".npz":
        raise UsageError(
            f"the output folder {out} names a file: a run writes a folder (its bundle is "
            f"{out.with_suffix('')}/{WEIGHTS}); give {out.with_suffix('')}", settings=("the output folder",)
        )
    if out.exists() and not out.is_dir():
        raise UsageError(f"the output folder {out} exists and is not a folder", settings=("the output folder",))
    if not out.parent.is_dir():
        raise UsageError(f"the output folder {out}: folder {out.parent} does not exist (gripkit does not create it)",
                         settings=("the output folder",))
    target = RunFolder(out)
    state = target.state()
    if state is RunState.FOREIGN:
        raise UsageError(f"the output folder {out} holds files that are not a training run's; not used, even when "
                         "replacing", settings=("the output folder", "when replacing"))
    if state is RunState.NEW:
        created = not out.exists()
        try:
            out.mkdir(exist_ok=True)
        except OSError as exc:
            raise DataError(f"the output folder {out}: cannot create the folder ({exc.strerror or exc})",
                            settings=("the output folder",)) from None
        return RunClaim(target, target, [_Lock(out, "the output folder")], created=created)
    if not force:
        what = "a finished run" if state is RunState.FINISHED else "an unfinished run"
        raise UsageError(
            f"the output folder {out} already holds {what} (continue it by resuming, or start over by replacing "
            "it: the new run takes its place once it has finished)",
            settings=("the output folder", "resuming", "replacing it"),
        )
    old = _Lock(out, "the output folder")  # nobody may resume the old run while the new one is training to replace it
    staging = out.with_name(f".{out.name}.replacing")
    try:
        if staging.exists():
            _Lock(staging, "the output folder").release()  # refused if a --force run is still writing there
            shutil.rmtree(staging)  # left by a killed --force run: it never replaced anything
        staging.mkdir()
    except UsageError:
        old.release()
        raise
    except OSError as exc:
        old.release()
        raise DataError(f"the output folder {out}: cannot create {staging} ({exc.strerror or exc})",
                        settings=("the output folder",)) from None
    return RunClaim(target, RunFolder(staging), [old, _Lock(staging, "the output folder")], created=True)


def claim_resume(folder: Path) -> RunClaim:
    """The folder of the run to continue: it must be a run's, with its configuration."""
    run = RunFolder(folder)
    _restore_stopped_swap(folder)
    if not folder.is_dir():
        raise UsageError(f"the run to resume {folder}: no such run folder", settings=("the run to resume",))
    state = run.state()
    if state is RunState.FOREIGN or not run.config.is_file():
        raise UsageError(f"the run to resume {folder}: not a training run's folder (no {CONFIG})",
                         settings=("the run to resume",))
    return RunClaim(run, run, [_Lock(folder, "the run to resume")], created=False, new=False)
