"""Ctrl-C and SIGTERM stop the long dataset commands at once: exit 130, one line, no temporary file or
folder, no output. Real subprocesses, real signals, a dataset recorded by `gripkit collect --sim`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gripkit.cli import main
from gripkit.interrupts import stop_signals_as_interrupt
from tests.test_letac_import import tree  # noqa: F401 - the fixture

GRIPKIT = [sys.executable, "-m", "gripkit"]


@pytest.fixture(scope="module")
def wood(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stop") / "wood"
    main(["collect", "--sim", "--material", "wood", "--trials", "3", "--quiet", "--out", str(out)])
    return out


def _wait_for(path: Path, process: subprocess.Popen, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        assert process.poll() is None, f"ended before {path.name} appeared: {process.communicate()}"
        assert time.monotonic() < deadline, f"{path.name} never appeared"
        time.sleep(0.02)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("after_s", [0.3, 1.5])
def test_pack_stops_on_the_first_signal_and_leaves_nothing(wood: Path, tmp_path: Path, signum, after_s) -> None:
    out = tmp_path / "wood.h5"
    tmp = tmp_path / ".wood.h5.tmp"
    process = subprocess.Popen(
        [*GRIPKIT, "dataset", "pack", str(wood), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    _wait_for(tmp, process)  # validation is over: h5py is writing
    time.sleep(after_s)
    assert process.poll() is None, "the pack ended before the signal: make the dataset larger"
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, (stdout, stderr)
    assert stdout == ""
    assert stderr.splitlines() == [f"gripkit: error: packing stopped by the user; nothing written at {out}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


_SIGNAL_MID_VALIDATE = """
import os, signal, sys
from gripkit.dataset.validate import images as validate_images
shape, seen = validate_images.image_shape, []
def signalling(path):
    seen.append(path)
    if len(seen) == 5:
        os.kill(os.getpid(), signal.SIGTERM)
    return shape(path)
validate_images.image_shape = signalling
from gripkit.cli import main
main(sys.argv[1:])
"""


def test_validate_stops_on_sigterm_with_exit_130(wood: Path) -> None:
    """SIGTERM while the images are checked (sent from the fifth image, so neither a fast machine nor a slow
    one can let validate finish first or be signalled before it starts)."""
    result = subprocess.run([sys.executable, "-c", _SIGNAL_MID_VALIDATE, "dataset", "validate", str(wood)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 130, result
    assert result.stderr.splitlines() == [f"gripkit: error: validation of {wood} stopped by the user"]


_SIGNAL_ON_THIRD_FRAME = """
import os, signal, sys
from gripkit.collect.letac import importer as letac_import
convert, started = letac_import._Writer._convert, []
def converting(self, png, frame):
    started.append(png)
    if len(started) == 3:
        os.kill(os.getpid(), signal.SIG{name})
    return convert(self, png, frame)
letac_import._Writer._convert = converting
from gripkit.cli import main
main(sys.argv[1:])
"""


@pytest.mark.parametrize("name", ["INT", "TERM"])
def test_import_letac_stops_mid_import_and_removes_its_staging_folder(tree: Path, tmp_path: Path, name) -> None:  # noqa: F811
    out = tmp_path / "ds"
    result = subprocess.run(
        [sys.executable, "-c", _SIGNAL_ON_THIRD_FRAME.replace("{name}", name), "dataset", "import-letac",
         str(tree), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 130, result
    assert result.stderr.splitlines() == [f"gripkit: error: import stopped by the user; nothing written at {out}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["letac"]


class _SignalsOnCollection:
    """Sends SIGINT from a garbage-collection callback: Python prints the KeyboardInterrupt raised there as
    "Exception ignored" and drops it, as when h5py closes an object through a weakref callback."""

    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_stop_swallowed_by_a_finaliser_is_raised_again_as_the_scope_ends() -> None:
    reached_the_end = False
    with pytest.raises(KeyboardInterrupt), stop_signals_as_interrupt():
        _SignalsOnCollection()  # dropped at once: the interrupt is raised inside __del__ and swallowed
        reached_the_end = True
    assert reached_the_end  # the swallowed one did not stop the block; the scope's end did


def test_an_ignored_signal_stays_ignored() -> None:
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stop_signals_as_interrupt():
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def _wait_until_caught(process: subprocess.Popen[str], timeout_s: float = 10.0) -> None:
    """Until gripkit's entry point has taken the stop signals (SIGTERM's and SIGHUP's bits in /proc/PID/status
    SigCgt: Python itself catches only SIGINT), or the process has ended. Before that, a signal ends the
    interpreter before any gripkit code has run, which no code of ours can help."""
    taken = [s for s in (signal.SIGTERM, signal.SIGHUP) if signal.getsignal(s) is not signal.SIG_IGN]  # inherited
    deadline = time.monotonic() + timeout_s
    while process.poll() is None and time.monotonic() < deadline:
        try:
            status = Path(f"/proc/{process.pid}/status").read_text()
        except OSError:
            return
        caught = next((line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), "0")
        if all(int(caught, 16) >> (signum - 1) & 1 for signum in taken):
            return
        time.sleep(0.002)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=["TERM", "HUP", "INT"])
@pytest.mark.parametrize("after_s", [0.1, 0.2, 0.3])
def test_a_stop_signal_while_a_command_starts_is_one_line_and_130(tmp_path: Path, signum, after_s) -> None:
    """Before a command has set up its own clean-up (the CLI's imports, the command's own): one line naming the
    signal, exit 130, never a bare -15 or a traceback."""
    out = tmp_path / "snap.png"
    process = subprocess.Popen(
        [*GRIPKIT, "sim", "snapshot", "--object", "wood_block", "--width", "30", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    started = time.monotonic()
    _wait_until_caught(process)  # a loaded machine may take longer than after_s just to start Python
    time.sleep(max(0.0, after_s - (time.monotonic() - started)))
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=60)
    if process.returncode == 0:
        pytest.skip(f"the snapshot was written within {after_s} s: nothing left to stop")
    cause = {signal.SIGTERM: "SIGTERM", signal.SIGHUP: "SIGHUP (the terminal closed)",
             signal.SIGINT: "the user (Ctrl-C)"}[signum]
    assert (process.returncode, stderr.splitlines()) == (130, [f"gripkit: error: interrupted: stopped by {cause}"])
    assert not out.exists()
