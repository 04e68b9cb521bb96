"""Runs spread over worker processes (spawned, each building its own simulated rig per run).

A worker takes one run at a time and sends back its result; a worker that dies mid-run (killed, out of memory,
a crash in native code) makes that run a `CRASHED` failure with one line and is replaced, the other runs go on.
Workers ignore the stop signals (Ctrl-C, SIGTERM, SIGHUP: a closed terminal or a job scheduler signals the whole
process group): the parent catches the one it gets, ends them with SIGKILL (they hold no device but their own
simulation) and returns what had finished, marked interrupted and by what. A worker whose parent is gone (killed
with -9) ends quietly at its next message.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from gripkit.errors import one_line
from gripkit.evaluate.judge import Outcome
from gripkit.evaluate.runs import RunResult, RunSpec, failed, run_one
from gripkit.interrupts import STOP_SIGNALS, deferred_stop, leave_stop_signals_to_the_parent, stop_cause

STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class Batch:
    """The results that finished, in the order of the specs, and whether Ctrl-C cut the batch short."""

    results: list[RunResult]
    interrupted: bool
    stopped_by: str = ""
    """What cut it short, as a stop line says it ("stopped by SIGTERM"); empty when nothing did."""


def _worker(conn: Connection) -> None:
    """A worker's life: runs until told to stop (None) or its parent is gone. Stop signals are the parent's."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    leave_stop_signals_to_the_parent()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone: no one to run for
        if task is None:
            return
        index, spec = task
        try:
            result = run_one(spec)
        except Exception as exc:  # noqa: BLE001 - a bug in one run must not cost the others
            result = failed(spec, Outcome.FAULT, f"internal error: {type(exc).__name__}: {one_line(exc)}")
        try:
            conn.send((index, result))
        except OSError:
            return


class _Slot:
    """One worker process and the run it has in hand."""

    def __init__(self, context: Any) -> None:
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.task: tuple[int, RunSpec] | None = None

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.process.join(STOP_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()  # it ignores SIGTERM
            self.process.join(STOP_TIMEOUT_S)
        self.conn.close()

    def kill(self) -> None:
        self.process.kill()
        self.process.join(STOP_TIMEOUT_S)
        self.conn.close()


def run_all(
    specs: Sequence[RunSpec], *, jobs: int, on_result: Callable[[RunResult], None] | None = None
) -> Batch:
    """Run every spec on at most `jobs` worker processes; results come back in the specs' order."""
    context = multiprocessing.get_context("spawn")
    pending = deque(enumerate(specs))
    done: dict[int, RunResult] = {}
    slots: list[_Slot] = []
    stopped_by = ""

    def finish(index: int, result: RunResult) -> None:
        done[index] = result
        if on_result is not None:
            on_result(result)

    try:
        while pending or any(slot.task for slot in slots):
            while len(slots) < min(jobs, len(pending) + sum(1 for s in slots if s.task)):
                with deferred_stop():  # a stop taken mid-spawn would leave a worker no slot knows to end
                    slots.append(_Slot(context))
            for slot in slots:
                if slot.task is None and pending:
                    slot.task = pending.popleft()
                    try:
                        slot.conn.send(slot.task)
                    except OSError:
                        pass  # it died before it could take the run: its sentinel says so below
            busy = [slot for slot in slots if slot.task is not None]
            ready = wait([s.conn for s in busy] + [s.process.sentinel for s in busy])
            for slot in busy:
                if slot.conn in ready:
                    try:
                        index, result = slot.conn.recv()
                    except (EOFError, OSError):
                        pass  # it died as it answered: the sentinel below says so
                    else:
                        slot.task = None
                        finish(index, result)
                        continue
                if slot.process.sentinel in ready or not slot.process.is_alive():
                    assert slot.task is not None
                    index, spec = slot.task
                    slot.process.join(STOP_TIMEOUT_S)
                    code = slot.process.exitcode
                    finish(index, failed(spec, Outcome.CRASHED, f"the run's process died (exit code {code})"))
                    slot.kill()
                    slots.remove(slot)
    except KeyboardInterrupt as exc:
        stopped_by = stop_cause(exc)
        for slot in slots:
            slot.kill()
        slots = []
    finally:
        for slot in slots:
            slot.stop()
    return Batch([done[i] for i in sorted(done)], bool(stopped_by), stopped_by)
