"""The background pair writer of one sub-trial: PNG encoding on its own two threads, disk writes in order on
a third, so the caller of `put` never waits on the encoder or the disk; `close` writes what is queued and ends
all three threads."""

from __future__ import annotations

import contextlib
import os
import queue
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.fsio import io_error, write_fsynced
from gripkit.dataset.journal import journal_line
from gripkit.dataset.names import JOURNAL_FILE
from gripkit.dataset.png import encode_png
from gripkit.errors import DataError

QUEUE_DEPTH = 8
"""Pairs waiting to be encoded and written before `put` blocks: bounds memory to a few MB."""
ENCODER_THREADS = 2


class PairSink:
    """Writes the pairs of one sub-trial into `folder`, journalling each in `journal_fd` (which it closes).

    Each pair: both PNGs written and fsynced, then one journal line. The first write error (ENOSPC ...) is kept
    in `error` for the caller to raise at its next call; later pairs are then dropped, earlier ones kept.
    """

    def __init__(self, folder: Path, journal_fd: int) -> None:
        self._folder = folder
        self._journal_fd = journal_fd
        self._pool = ThreadPoolExecutor(max_workers=ENCODER_THREADS, thread_name_prefix="gripkit-png")
        for _ in range(ENCODER_THREADS):  # started now, so that no `put` waits for a thread start
            self._pool.submit(int)
        self._queue: queue.Queue[tuple[tuple[Future[bytes], ...], FrameRecord] | None] = queue.Queue(
            maxsize=QUEUE_DEPTH
        )
        self.error: DataError | None = None
        self.written: list[FrameRecord] = []
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="gripkit-writer", daemon=True)
        self._thread.start()

    def put(self, images_rgb: tuple[np.ndarray, ...], record: FrameRecord) -> None:
        copies = [image.copy() for image in images_rgb]  # the caller may reuse its buffers at once
        self._queue.put((tuple(self._pool.submit(encode_png, copy) for copy in copies), record))

    def close(self) -> list[FrameRecord]:
        """Write everything queued, stop the threads; return the pairs that reached the disk."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join()
            self._pool.shutdown(wait=True)
            with contextlib.suppress(OSError):
                os.close(self._journal_fd)
        return self.written

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            futures, record = item
            if self.error is not None:
                continue
            path = self._folder
            try:
                for name, future in zip(record.files, futures, strict=True):
                    path = self._folder / name
                    write_fsynced(path, future.result())
                path = self._folder / JOURNAL_FILE
                os.write(self._journal_fd, journal_line(record))
                os.fsync(self._journal_fd)  # a journalled pair survives a power loss, not only a kill
                self.written.append(record)
            except OSError as exc:
                self.error = io_error(path, exc)
            except Exception as exc:  # noqa: BLE001 - an encoder failure must reach the caller, not kill the thread
                self.error = DataError(f"cannot encode {path}: {exc}")
            if self.error is not None:
                for name in record.files:  # the failed pair is not journalled: none of its files may stay
                    with contextlib.suppress(OSError):
                        (self._folder / name).unlink()
