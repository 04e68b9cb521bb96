"""Rig-file limits for hand-driven grippers, `sim gripper --object`, `sim snapshot` and `devices --write-rig`."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import cv2
import pytest

from gripkit.rig.config import load_rig_file
from tests.test_cli_gripper import SimGripper, assert_one_line_failure, gripkit

RIG = """
[agent1.gripper]
port = "{port}"
min_opening_mm = 10.0
max_opening_mm = 70.0
max_speed_mm_s = 150.0
[agent1.sensor]
serial = "AAAA-AAAA"
[agent2.gripper]
port = "/dev/ttyUSB7"
[agent2.sensor]
serial = "BBBB-BBBB"
"""


def width_of(summary: str) -> float:
    """The opening in a `gripper` command's summary line ("width 10.1 mm, ...")."""
    return float(summary.split()[1])


@pytest.fixture(autouse=True)
def calibration_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "calibration.json"
    monkeypatch.setenv("GRIPKIT_CALIBRATION", str(path))
    return path


def test_rig_file_limits_protect_the_sensors(tmp_path: Path) -> None:
    sim = SimGripper()
    try:
        rig = tmp_path / "rig.toml"
        rig.write_text(RIG.format(port=sim.address))
        assert gripkit("gripper", "activate", "--port", sim.address).returncode == 0
        closed = gripkit("gripper", "--rig", str(rig), "close", "--speed", "150", "--port", sim.address)
        assert closed.returncode == 0, closed.stderr
        assert "no opening limit" not in closed.stderr, "the rig file names it: its limits apply, no warning"
        assert 10.0 <= width_of(closed.stdout) < 10.4, "close stops at the rig's safe minimum (rounded inward)"
        opened = gripkit("gripper", "--rig", str(rig), "open", "--speed", "150", "--port", sim.address)
        assert 69.5 < width_of(opened.stdout) <= 70.0
        refused = gripkit("gripper", "--rig", str(rig), "move", "--width", "5", "--port", sim.address)
        assert_one_line_failure(refused, 2, "outside the limits 10..70 mm")
        status = json.loads(gripkit("gripper", "status", "--json", "--port", sim.address).stdout)
        assert abs(status["width_mm"] - 70.0) < 0.4, "the refused move sent nothing"
        other = gripkit("gripper", "--rig", str(rig), "status", "--port", "/dev/ttyUSB9")
        assert_one_line_failure(other, 2, "names no gripper at /dev/ttyUSB9")
        # calibration closes fully: where the rig file protects sensors it takes an explicit --full-stroke
        refused = gripkit("gripper", "--rig", str(rig), "calibrate", "--port", sim.address)
        assert_one_line_failure(refused, 2, f"limits the gripper at {sim.address} to 10..70 mm", "--full-stroke")
        assert abs(json.loads(gripkit("gripper", "status", "--json", "--port", sim.address).stdout)["width_mm"]
                   - 70.0) < 0.4
        calibrated = gripkit("gripper", "--rig", str(rig), "calibrate", "--full-stroke", "--port", sim.address)
        assert calibrated.returncode == 0 and "3 counts open, 230 closed" in calibrated.stdout, calibrated.stderr
        assert gripkit("gripper", "--rig", str(rig), "open", "--speed", "150", "--port", sim.address).returncode == 0
        # a 2F-140's counts would put the 2F-85's fingers millimetres inside the limits: refused, nothing sent
        wrong_model = gripkit("gripper", "--rig", str(rig), "close", "--model", "2F-140", "--port", sim.address)
        assert_one_line_failure(wrong_model, 2, "the given model (--model) 2F-140 contradicts rig file", "a 2F-85")
        assert abs(json.loads(gripkit("gripper", "status", "--json", "--port", sim.address).stdout)["width_mm"]
                   - 70.0) < 0.4
    finally:
        assert sim.stop() == 0


TCP_RIG = """
[agent1.gripper]
tcp = "127.0.0.1:{port}"
min_opening_mm = 20.0
max_speed_mm_s = 150.0
[agent1.sensor]
serial = "AAAA-AAAA"
[agent2.gripper]
port = "{link}"
min_opening_mm = 15.0
max_speed_mm_s = 150.0
[agent2.sensor]
serial = "BBBB-BBBB"
"""


def test_no_spelling_of_an_address_skips_the_rig_files_limits(tmp_path: Path) -> None:
    """./gripkit.toml names agent 1 at 127.0.0.1:PORT (min 20 mm) and agent 2 by a link to its tty (min 15 mm):
    every other spelling of either gets those limits; `close` stops there, `calibrate` asks for --full-stroke."""
    tcp, pty = SimGripper("--tcp", "0"), SimGripper()
    try:
        port = tcp.address.rsplit(":", 1)[1]
        link = tmp_path / "usb-FTDI_FT230X_DQ00TEST-if00-port0"
        link.symlink_to(pty.address)
        (tmp_path / "gripkit.toml").write_text(TCP_RIG.format(port=port, link=link))
        for sim in (tcp, pty):
            assert gripkit("gripper", "activate", *sim.connection(), cwd=tmp_path).returncode == 0
        for host in ("localhost", "127.1", "127.0.0.1"):
            opened = gripkit("gripper", "open", "--speed", "150", "--tcp", f"{host}:{port}", cwd=tmp_path)
            assert opened.returncode == 0, opened.stderr
            closed = gripkit("gripper", "close", "--speed", "150", "--tcp", f"{host}:{port}", cwd=tmp_path)
            assert closed.returncode == 0 and closed.stderr == "", closed.stderr
            assert 20.0 <= width_of(closed.stdout) <= 20.4, (host, closed.stdout)  # one count is 0.37 mm
            calibrate = gripkit("gripper", "calibrate", "--tcp", f"{host}:{port}", cwd=tmp_path)
            assert_one_line_failure(calibrate, 2, "limits the gripper at", "to 20..85 mm", "--full-stroke")
        closed = gripkit("gripper", "close", "--speed", "150", "--port", pty.address, cwd=tmp_path)
        assert closed.returncode == 0 and 15.0 <= width_of(closed.stdout) <= 15.4, closed.stdout
        calibrate = gripkit("gripper", "calibrate", "--port", pty.address, "--no-limits", cwd=tmp_path)
        assert_one_line_failure(calibrate, 2, "to 15..85 mm", "--full-stroke")
        assert "warning: lifting the limits (--no-limits) is not needed" in calibrate.stderr, "the rig's limits apply"
        elsewhere = gripkit("gripper", "close", "--tcp", f"127.0.0.2:{port}", cwd=tmp_path)
        assert_one_line_failure(elsewhere, 2, f"no rig file names the gripper at tcp://127.0.0.2:{port}",
                                "motion refused", "--no-limits")
    finally:
        assert tcp.stop() == 0 and pty.stop() == 0


def test_sim_gripper_holds_a_catalog_object() -> None:
    sim = SimGripper("--tcp", "0", "--object", "pvc_pipe")
    try:
        assert gripkit("gripper", "activate", *sim.connection()).returncode == 0
        closed = gripkit("gripper", "close", "--speed", "150", "--force-pct", "30", "--no-limits", *sim.connection())
        assert closed.returncode == 0, closed.stderr
        status = json.loads(gripkit("gripper", "status", "--json", *sim.connection()).stdout)
        assert status["object"] == "contact_closing"
        assert 30.0 < status["width_mm"] < 33.4, "a stiff pipe stops the fingers just inside its diameter"
    finally:
        assert sim.stop(signal.SIGTERM) == 0


def test_sim_gripper_unknown_object() -> None:
    result = gripkit("sim", "gripper", "--object", "brick")
    assert_one_line_failure(result, 2, "unknown object 'brick'", "wood_block")


def test_sim_snapshot_writes_both_sensors(tmp_path: Path) -> None:
    out = tmp_path / "snap.png"
    result = gripkit("sim", "snapshot", "--object", "wood_block", "--width", "38.5", "--out", str(out))
    assert result.returncode == 0, result.stderr
    image = cv2.imread(str(out))
    assert image.shape == (240, 640, 3)
    left, right = image[:, :320].astype(int), image[:, 320:].astype(int)
    assert abs(left - right).mean() > 2, "two sensors differ"


def test_sim_snapshot_never_overwrites_unasked(tmp_path: Path) -> None:
    out = tmp_path / "snap.png"
    out.write_bytes(b"a figure kept for a paper")
    refused = gripkit("sim", "snapshot", "--object", "wood_block", "--width", "30", "--out", str(out))
    assert_one_line_failure(refused, 2, f"--out {out} already exists; pass --force")
    assert out.read_bytes() == b"a figure kept for a paper"
    forced = gripkit("sim", "snapshot", "--object", "wood_block", "--width", "30", "--out", str(out), "--force")
    assert forced.returncode == 0 and cv2.imread(str(out)).shape == (240, 640, 3), forced.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--object", "brick", "--width", "30"], "unknown object 'brick'"),
        (["--object", "wood_block", "--width", "90"],
         "--width must be a number in 0..85 mm (the simulated 2F-85's stroke), got 90.0"),
        (["--object", "wood_block", "--width", "30", "--out", "/no/such/dir/x.png"], "does not exist"),
        (["--object", "wood_block", "--width", "30", "--out", "snap.jpg"], "must end in .png"),
    ],
)
def test_sim_snapshot_bad_input(args: list[str], message: str, tmp_path: Path) -> None:
    if "--out" not in args:
        args = [*args, "--out", str(tmp_path / "x.png")]
    result = gripkit("sim", "snapshot", *args)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_devices_drafts_a_rig_file_and_never_overwrites(tmp_path: Path) -> None:
    rig = tmp_path / "gripkit.toml"
    first = gripkit("devices", "--json", "--write-rig", str(rig))
    assert first.returncode == 0, first.stderr
    report = json.loads(first.stdout)
    assert "serial_ports" in report and "tactile_sensors" in report
    assert load_rig_file(rig).grippers[0].limits.min_opening_mm == 6.0
    again = gripkit("devices", "--write-rig", str(rig))
    assert_one_line_failure(again, 2, "already exists")


def test_hand_driven_grippers_follow_the_rigs_calibration_rules(tmp_path: Path, calibration_file: Path) -> None:
    """`gripkit gripper` opens grippers as the rig does: a calibration is stored under the serial the rig file
    gives (where the rig looks first), and one measured on another model is refused rather than used."""
    from gripkit.drivers.robotiq.driver import Calibration, CalibrationStore
    from gripkit.rig.assembly import stored_calibration

    sim = SimGripper()
    try:
        rig = tmp_path / "rig.toml"
        rig.write_text(RIG.format(port=sim.address).replace('min_opening_mm = 10.0', 'serial = "GR-0001"\n'
                                                            'min_opening_mm = 10.0', 1))
        assert gripkit("gripper", "activate", "--port", sim.address).returncode == 0
        calibrated = gripkit("gripper", "--rig", str(rig), "calibrate", "--full-stroke", "--port", sim.address)
        assert calibrated.returncode == 0, calibrated.stderr
        assert "calibrated GR-0001: 3 counts open" in calibrated.stdout
        store = CalibrationStore(calibration_file)
        assert list(json.loads(calibration_file.read_text())["grippers"]) == ["GR-0001"]
        assert stored_calibration(load_rig_file(rig).grippers[0], store) == Calibration(3, 230)

        store.save(f"{sim.address}:9", Calibration(5, 220), model="2F-140")  # another model's counts, by address
        refused = gripkit("gripper", "status", "--port", sim.address)
        assert_one_line_failure(refused, 2, f"entry '{sim.address}:9' was measured on a 2F-140", "2F-85")
    finally:
        assert sim.stop() == 0


def test_an_implausible_calibration_is_refused_before_anything_moves(tmp_path: Path, calibration_file: Path) -> None:
    """Counts 0 open and 255 closed on a 2F-85 made `close` report 20 mm with the fingers at 13 mm: refused in one
    line naming the file, the gripper's key and the counts; the fingers stay where they were."""
    from gripkit.drivers.robotiq.driver import Calibration, CalibrationStore

    sim = SimGripper()
    try:
        rig = tmp_path / "rig.toml"
        rig.write_text(RIG.format(port=sim.address).replace('min_opening_mm = 10.0', 'serial = "GR-0001"\n'
                                                            'min_opening_mm = 20.0', 1))
        assert gripkit("gripper", "activate", "--port", sim.address).returncode == 0
        assert gripkit("gripper", "--rig", str(rig), "open", "--port", sim.address).returncode == 0
        CalibrationStore(calibration_file).save("GR-0001", Calibration(0, 255), model="2F-85")
        closed = gripkit("gripper", "--rig", str(rig), "close", "--port", sim.address)
        assert_one_line_failure(closed, 2, str(calibration_file), "'GR-0001'", "0 counts open and 255 closed",
                                "2F-85")
        status = json.loads(gripkit("gripper", "status", "--json", "--port", sim.address).stdout)
        assert abs(status["width_mm"] - 70.0) < 0.4, "nothing moved"
        again = gripkit("gripper", "--rig", str(rig), "calibrate", "--full-stroke", "--port", sim.address)
        assert again.returncode == 0 and "calibrated GR-0001: 3 counts open, 230 closed" in again.stdout, (
            "the bad entry does not stand in the way of the calibration that replaces it")
    finally:
        assert sim.stop() == 0
