"""The context manager of everything that closes (a gripper, the rig, the pair's worker, a dataset writer): `with
thing:` closes it however the block ends."""

from __future__ import annotations

from typing import Self


class ClosedOnExit:
    """A resource whose `with` block ends in its `close()`, however it ends (an error in the block goes on)."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
