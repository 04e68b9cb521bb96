"""Where a view goes: an .rrd file (`--save`), a viewer elsewhere (`--connect URL`), or a viewer spawned here.

Checked (`gripkit.commands.view.check_target`) before a rig is opened or a dataset read, so that a bad path or a
machine without a screen is one line before anything moves.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

from gripkit.errors import UsageError

CONNECT_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where a viewer spawned here (`rerun`, port 9876) listens."""


@dataclass(frozen=True)
class ViewTarget:
    """One view's destinations; `spawn` is true when neither a file nor a URL was given."""

    save: Path | None = None
    connect: str | None = None

    @property
    def spawn(self) -> bool:
        return self.save is None and self.connect is None

    @property
    def recording(self) -> ViewTarget | None:
        """The file part alone (every frame is kept there), None without --save."""
        return None if self.save is None else ViewTarget(save=self.save)

    @property
    def live(self) -> ViewTarget | None:
        """The viewer part alone (a URL, or a viewer spawned here), None when the view only goes to a file."""
        if self.connect is not None:
            return ViewTarget(connect=self.connect)
        return ViewTarget() if self.spawn else None

    def describe(self) -> str:
        parts = ([f"recorded to {self.save}"] if self.save else []) + ([f"sent to {self.connect}"] if self.connect
                                                                         else [])
        return ", ".join(parts) or "shown in the rerun viewer"


def check_viewer_can_start(save_option: str, connect_option: str) -> None:
    """A spawned viewer opens a window: refuse on a Linux machine without a display (it would die after ten
    seconds, leaving the stream talking to nobody), and where the `rerun` viewer program is missing."""
    elsewhere = f"record with {save_option} FILE.rrd, or stream to a viewer elsewhere with {connect_option} URL"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError(f"no display here to open the rerun viewer on (DISPLAY is not set): {elsewhere}")
    if viewer_program() is None:
        raise UsageError(f"the rerun viewer program is not installed (pip install 'gripkit[view]' brings it): "
                         f"{elsewhere}")


def viewer_program() -> str | None:
    """The `rerun` viewer beside this Python (a virtualenv's bin/ is often not on PATH), else on PATH."""
    import shutil

    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    return shutil.which("rerun")


def check_viewer_reachable(url: str, option: str, timeout_s: float = 2.0) -> None:
    """A viewer elsewhere must be listening before the run starts: rerun would otherwise buffer the whole run and
    give up only at the end."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(url.split("+", 1)[-1] if url.startswith("rerun+") else url.replace("rerun://", "https://", 1))
    try:
        port = parts.port or (443 if parts.scheme == "https" else 9876)
    except ValueError:
        raise UsageError(f"{option} {url!r}: the port is not a number") from None
    if not parts.hostname:
        raise UsageError(f"{option} {url!r}: no host in the address")
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {url}: no rerun viewer answers there ({exc.strerror or exc}); start one with "
                         f"`rerun` on that machine") from None
