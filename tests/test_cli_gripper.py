"""`gripkit gripper ...` end to end: real subprocesses against `gripkit sim gripper` (also a subprocess).

Every bad input must end with a non-zero exit, exactly one line on stderr and no traceback.
"""

from __future__ import annotations

import json
import os
import pty
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from gripkit.clock import RealClock
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator


@pytest.fixture(autouse=True)
def calibration_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Keep every run's calibration store out of the user's home."""
    path = tmp_path / "calibration.json"
    monkeypatch.setenv("GRIPKIT_CALIBRATION", str(path))
    return path


def gripkit(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=os.environ,
        cwd=cwd,
    )


def assert_one_line_failure(
    result: subprocess.CompletedProcess[str], exit_code: int, *fragments: str
) -> None:
    assert result.returncode == exit_code, result.stderr
    assert "Traceback" not in result.stderr
    # the no-limits warning of a gripper no rig file names may come first; the failure is one line
    lines = [line for line in result.stderr.strip().splitlines() if not line.startswith("gripkit: warning: ")]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("gripkit: error: ")
    for fragment in fragments:
        assert fragment in lines[0]


class SimGripper:
    """`gripkit sim gripper` running in a subprocess; `address` is the first line it printed."""

    def __init__(self, *args: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "gripkit.cli", "sim", "gripper", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None
        self.address = self.process.stdout.readline().strip()
        assert self.address, self.process.stderr.read() if self.process.stderr else ""

    def connection(self) -> list[str]:
        return ["--tcp", self.address] if ":" in self.address else ["--port", self.address]

    def stop(self, sig: int = signal.SIGINT) -> int:
        self.process.send_signal(sig)
        code = self.process.wait(timeout=10)
        assert self.process.stderr is not None
        self.stderr = self.process.stderr.read()
        return code


@pytest.fixture(scope="module")
def sim() -> Iterator[SimGripper]:
    gripper = SimGripper()
    yield gripper
    assert gripper.stop() == 0
    assert "Traceback" not in gripper.stderr


def status_json(sim: SimGripper) -> dict[str, object]:
    result = gripkit("gripper", "status", *sim.connection(), "--json")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


# ------------------------------------------------------------------------------- good paths
def test_activate_move_open_close_and_status(sim: SimGripper) -> None:
    activated = gripkit("gripper", "activate", *sim.connection())
    assert activated.returncode == 0, activated.stderr
    assert "sweeps the fingers fully open and fully closed" in activated.stderr
    again = gripkit("gripper", "activate", *sim.connection())
    assert again.returncode == 0 and "left alone" in again.stdout and again.stderr == ""

    moved = gripkit("gripper", "move", "--width", "40", "--speed", "150", "--no-limits", *sim.connection())
    assert moved.returncode == 0, moved.stderr
    assert "at_target" in moved.stdout
    status = status_json(sim)
    assert status["activated"] is True
    assert abs(float(status["width_mm"]) - 40.0) < 0.4  # type: ignore[arg-type]
    assert status["object"] == "at_target"
    assert status["fault"] == 0 and status["fault_text"] == "no fault"
    assert status["current_ma"] == 0.0

    refused = gripkit("gripper", "close", "--speed", "150", *sim.connection())
    assert_one_line_failure(refused, 2, "no rig file names the gripper at", "motion refused", "--no-limits")
    assert abs(float(status_json(sim)["width_mm"]) - 40.0) < 0.4, "nothing moved"  # type: ignore[arg-type]
    closed = gripkit("gripper", "close", "--speed", "150", "--no-limits", *sim.connection())
    assert closed.returncode == 0 and closed.stdout.startswith("width 0.0 mm, at_target")
    # --no-limits said so: one warning line, before it moves, that nothing limits it
    assert closed.stderr.startswith("gripkit: warning: limits lifted (--no-limits): no rig file names the gripper at ")
    assert len(closed.stderr.strip().splitlines()) == 1
    assert "0..85 mm of a 2F-85" in activated.stderr  # activation says what it will sweep
    opened = gripkit("gripper", "open", "--speed", "150", "--no-limits", *sim.connection())
    assert opened.returncode == 0 and opened.stdout.startswith("width 85.0 mm, at_target")


def test_closing_on_an_object_over_tcp_reports_contact_and_current() -> None:
    sim = SimGripper("--tcp", "0", "--object-width", "30")
    try:
        host, port = sim.address.split(":")
        assert host == "127.0.0.1" and int(port) > 0
        assert gripkit("gripper", "activate", *sim.connection()).returncode == 0
        closed = gripkit("gripper", "close", "--force-pct", "60", "--speed", "150", "--no-limits", *sim.connection())
        assert closed.returncode == 0, closed.stderr
        status = status_json(sim)
        assert status["object"] == "contact_closing"
        assert 20.0 < float(status["width_mm"]) < 30.0  # type: ignore[arg-type]
        assert float(status["current_ma"]) > 0  # type: ignore[arg-type]
    finally:
        assert sim.stop(signal.SIGTERM) == 0


def test_calibrate_stores_the_counts_for_later_commands(sim: SimGripper, calibration_file: Path) -> None:
    assert gripkit("gripper", "activate", *sim.connection()).returncode == 0
    assert_one_line_failure(gripkit("gripper", "calibrate", *sim.connection()), 2, "calibration refused",
                            "--no-limits")
    result = gripkit("gripper", "calibrate", "--no-limits", *sim.connection())
    assert result.returncode == 0, result.stderr
    assert "3 counts open, 230 closed" in result.stdout
    stored = json.loads(calibration_file.read_text())
    assert stored["grippers"][f"{sim.address}:9"] == {
        "counts_open": 3,
        "counts_closed": 230,
        "model": "2F-85",
    }



def test_quiet_keeps_the_warnings_that_keep_hands_clear(sim: SimGripper, calibration_file: Path) -> None:
    """`--quiet` drops notes, not the warning that the fingers are about to sweep or close fully."""
    activated = gripkit("--quiet", "gripper", "activate", "--reset", *sim.connection())
    assert activated.returncode == 0, activated.stderr
    assert "gripkit: warning: activation sweeps the fingers fully open and fully closed" in activated.stderr
    calibrated = gripkit("--quiet", "gripper", "calibrate", "--no-limits", *sim.connection())
    assert calibrated.returncode == 0, calibrated.stderr
    assert "gripkit: warning: calibration opens and closes the fingers fully: the jaws must be empty" in (
        calibrated.stderr)

# -------------------------------------------------------------------------------- bad inputs
def test_missing_port() -> None:
    assert_one_line_failure(
        gripkit("gripper", "status", "--port", "/dev/ttyUSB97"), 3, "/dev/ttyUSB97", "no such serial port"
    )


def test_nothing_on_the_port() -> None:
    master, slave = pty.openpty()
    try:
        path = os.ttyname(slave)
        assert_one_line_failure(
            gripkit("gripper", "status", "--port", path),
            3,
            path,
            "115200 baud",
            "slave id 9",
            "nothing answered",
            "gripkit devices",
        )
    finally:
        os.close(master)
        os.close(slave)


def test_wrong_slave_id(sim: SimGripper) -> None:
    assert_one_line_failure(
        gripkit("gripper", "status", *sim.connection(), "--slave-id", "5"), 3, sim.address, "slave id 5"
    )


def test_out_of_range_width_sends_nothing(sim: SimGripper) -> None:
    assert gripkit("gripper", "activate", *sim.connection()).returncode == 0
    before = status_json(sim)
    for width in ("90", "nan"):
        assert_one_line_failure(
            gripkit("gripper", "move", "--width", width, *sim.connection()), 2, "outside the limits 0..85 mm"
        )
    assert status_json(sim)["requested_counts"] == before["requested_counts"]
    # refused before connecting: even with no gripper at all it is the limit that is reported
    assert_one_line_failure(
        gripkit("gripper", "move", "--width", "90", "--port", "/dev/ttyUSB97"), 2, "outside the limits"
    )


def test_out_of_range_speed_and_force() -> None:
    assert_one_line_failure(
        gripkit("gripper", "move", "--width", "40", "--speed", "10", "--port", "/dev/ttyUSB97"),
        2,
        "speed 10.0 mm/s",
    )
    assert_one_line_failure(
        gripkit("gripper", "close", "--force-pct", "101", "--port", "/dev/ttyUSB97"), 2,
        "--force-pct must be a number in 0..100 %, got 101.0",
    )


def test_latched_fault_is_refused_and_recovered_with_reset() -> None:
    model = GripperModel(clock=RealClock(), activation_s=0.2)
    with RobotiqEmulator(model) as emulator:
        path = emulator.serve_pty()
        assert gripkit("gripper", "activate", "--port", path).returncode == 0
        emulator.raise_fault(0x0E)
        assert_one_line_failure(
            gripkit("gripper", "activate", "--port", path), 4, "0x0E", "overcurrent", "--reset"
        )
        assert_one_line_failure(gripkit("gripper", "move", "--width", "30", "--no-limits", "--port", path), 4,
                                "0x0E")
        recovered = gripkit("gripper", "activate", "--reset", "--port", path)
        assert recovered.returncode == 0, recovered.stderr
        moved = gripkit("gripper", "move", "--width", "30", "--no-wait", "--no-limits", "--port", path)
        assert moved.returncode == 0 and "moving" in moved.stdout


@pytest.mark.parametrize("timeout", ["0", "-1", "nan"])
def test_a_timeout_that_is_not_positive_moves_nothing(sim: SimGripper, timeout: str) -> None:
    assert gripkit("gripper", "activate", *sim.connection()).returncode == 0
    assert gripkit("gripper", "move", "--width", "60", "--no-limits", *sim.connection()).returncode == 0
    result = gripkit("gripper", "move", "--width", "30", "--timeout", timeout, "--no-limits", *sim.connection())
    assert_one_line_failure(result, 2, f"--timeout must be a number > 0 and <= 600 s, got {float(timeout)}")
    assert abs(status_json(sim)["width_mm"] - 60.0) < 0.4


def test_the_gripper_must_be_named_once() -> None:
    assert_one_line_failure(
        gripkit("gripper", "status"), 2, "a serial port (--port PORT) or a TCP address (--tcp HOST:PORT)"
    )
    assert_one_line_failure(
        gripkit("gripper", "status", "--port", "/dev/ttyUSB97", "--tcp", "localhost:5020"), 2, "either"
    )
    assert_one_line_failure(gripkit("gripper", "status", "--tcp", "localhost"), 2, "HOST:PORT")



@pytest.mark.parametrize("command", [("move", "--width", "10"), ("open",), ("close",), ("calibrate",)])
def test_a_gripper_not_named_is_the_only_line(command: tuple[str, ...]) -> None:
    """Refused before anything else is said: no warning about "the gripper at None" ahead of the error."""
    result = gripkit("gripper", *command)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.splitlines() == [
        "gripkit: error: name the gripper with either a serial port (--port PORT) or a TCP address (--tcp HOST:PORT); "
        "the device listing (`gripkit devices`) shows the ports"
    ]

def test_unknown_model_and_bad_sim_options() -> None:
    assert_one_line_failure(
        gripkit("gripper", "status", "--port", "/dev/ttyUSB97", "--model", "3F"), 2, "'3F'"
    )
    assert_one_line_failure(gripkit("sim", "gripper", "--object-width", "200"), 2, "--object-width")
    assert_one_line_failure(gripkit("sim", "gripper", "--model", "2F-99"), 2, "2F-99")


def test_sim_on_a_tcp_port_in_use() -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert_one_line_failure(
            gripkit("sim", "gripper", "--tcp", str(port)), 3, f"127.0.0.1:{port}", "in use"
        )


def test_refused_tcp_connection() -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    assert_one_line_failure(
        gripkit("gripper", "status", "--tcp", f"127.0.0.1:{port}"),
        3,
        f"127.0.0.1:{port}",
        "connection refused",
    )


# ------------------------------------------------------------------------------- stop signals
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["INT", "TERM", "HUP"])
@pytest.mark.parametrize("command", ["close", "move"])
def test_a_stop_signal_stops_the_fingers_short_of_the_target(signum: int, command: str) -> None:
    """The real command in a subprocess closing slowly on an emulated gripper (wall clock, loopback TCP): the
    signal stops the fingers where they are, one line names the signal, exit 130, and they stay there."""
    model = GripperModel(clock=RealClock(), activation_s=0.2)
    with RobotiqEmulator(model) as emulator:
        host, port = emulator.serve_tcp()
        where = ["--tcp", f"{host}:{port}", "--no-limits"]
        assert gripkit("gripper", "activate", *where[:2]).returncode == 0
        args = ["close"] if command == "close" else ["move", "--width", "5"]
        process = subprocess.Popen([sys.executable, "-m", "gripkit", "gripper", *args, "--speed", "20", *where],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 30
            while model.opening_mm() > 70.0:  # the close is under way (85 mm to 0 takes 4 s at 20 mm/s)
                assert process.poll() is None and time.monotonic() < deadline, process.communicate()
                time.sleep(0.01)
            process.send_signal(signum)
            stdout, stderr = process.communicate(timeout=30)
        finally:
            process.kill()
        stopped_at = model.opening_mm()
        assert process.returncode == 130, (stdout, stderr)
        name = {signal.SIGINT: "the user (Ctrl-C)", signal.SIGTERM: "SIGTERM",
                signal.SIGHUP: "SIGHUP (the terminal closed)"}[signum]
        lines = [line for line in stderr.splitlines() if not line.startswith("gripkit: warning: ")]
        head = f"gripkit: error: gripper {command} at tcp://{host}:{port}: stopped by {name}; fingers stopped at "
        assert len(lines) == 1 and lines[0].startswith(head) and lines[0].endswith(" mm"), stderr
        assert abs(float(lines[0].removeprefix(head).removesuffix(" mm")) - stopped_at) < 1.0, "says where"
        assert stdout == "" and "Traceback" not in stderr
        assert model.command().rGTO == 0, "the stop command reached the gripper"
        assert 30.0 < stopped_at < 70.0, f"stopped short of the target, at {stopped_at:.1f} mm"
        time.sleep(0.3)
        assert abs(model.opening_mm() - stopped_at) < 0.5, "and stays there"


def test_every_gripper_command_takes_the_same_options_in_the_same_order() -> None:
    """The options naming the gripper, and those of the three motion commands, are declared once as groups
    (`gripkit.commands.gripper`): each command lists them whole, in the groups' order, around its own."""
    import typer.main

    from gripkit.cli import app

    group = typer.main.get_command(app).commands["gripper"]
    listed = {name: [param.opts[0] for param in command.params] for name, command in group.commands.items()}
    address = ["--port", "--tcp", "--slave-id", "--baud", "--model", "--serial"]
    motion = ["--speed", "--force-pct", "--force", *address, "--no-wait", "--timeout", "--no-limits"]
    assert listed == {
        "activate": [*address, "--reset", "--timeout"],
        "calibrate": [*address, "--timeout", "--full-stroke", "--no-limits"],
        "move": ["--width", *motion],
        "open": motion,
        "close": motion,
        "status": [*address, "--json"],
    }
