"""Rig files: every key checked, every problem named with its file and key."""

from pathlib import Path

import pytest

from gripkit.clock import SimClock
from gripkit.drivers.base import GripperLimits, SafeState
from gripkit.drivers.robotiq.driver import Calibration, CalibrationStore
from gripkit.errors import ConfigError, UsageError
from gripkit.rig.assembly import open_rig_gripper, resolve_rig_file, rig_file_if_any, sensor_agents
from gripkit.rig.config import GripperConfig, draft_rig_file, load_rig_file
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator

GOOD = """
[rig]
safe_state = "open"

[agent1.gripper]
port = "/dev/ttyUSB0"
model = "2F-85"
min_opening_mm = 6.0
max_speed_mm_s = 40

[agent1.sensor]
serial = "28J3-CWXU"

[agent2.gripper]
tcp = "192.168.1.10:54321"
slave_id = 9
model = "2F-140"

[agent2.sensor]
serial = "28J3-ABCD"
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def test_good_rig_file(tmp_path: Path) -> None:
    rig = load_rig_file(write(tmp_path, GOOD))
    assert rig.safe_state is SafeState.OPEN
    first, second = rig.grippers
    assert first.port == "/dev/ttyUSB0" and first.tcp is None and first.slave_id == 9 and first.baud == 115200
    assert first.limits.min_opening_mm == 6.0 and first.limits.max_speed_mm_s == 40.0
    assert first.limits.max_opening_mm == 85.0
    assert second.tcp == ("192.168.1.10", 54321) and second.limits.max_opening_mm == 140.0
    assert [s.serial for s in rig.sensors] == ["28J3-CWXU", "28J3-ABCD"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace('serial = "28J3-ABCD"\n', ""), "agent2.sensor.serial is missing"),
        (lambda t: t.replace('tcp = "192.168.1.10:54321"', 'port = "/dev/ttyUSB0"'), "both use /dev/ttyUSB0"),
        (lambda t: t.replace("28J3-ABCD", "28J3-CWXU"), "both name serial 28J3-CWXU"),
        (lambda t: t.replace('model = "2F-140"', 'model = "2F-99"'), "agent2.gripper.model must be one of"),
        (lambda t: t.replace('model = "2F-140"', 'model = ["2F-140"]'), "agent2.gripper.model must be one of"),
        (lambda t: t.replace('safe_state = "open"', 'safe_state = "drop"'), "rig.safe_state must be"),
        (lambda t: t.replace("max_speed_mm_s = 40", "max_speed_mm_s = 400"), "exceeds the 2F-85 top speed"),
        (lambda t: t.replace("max_speed_mm_s = 40", "max_speed = 40"), "unknown key agent1.gripper.max_speed"),
        (lambda t: t.replace("min_opening_mm = 6.0", "min_opening_mm = 90.0"), "agent1.gripper"),
        (lambda t: t.replace("slave_id = 9", "slave_id = 300"),
         "agent2.gripper.slave_id must be a whole number in 1..247, got 300"),
        (lambda t: t.replace('tcp = "192.168.1.10:54321"', 'tcp = "nohost"'), "agent2.gripper.tcp must be"),
        (lambda t: t.replace("[agent2.gripper]", "[agent3.gripper]"), "unknown key agent3 (did you mean agent2?)"),
        (lambda t: t.replace('safe_state = "open"', "safe_state = "), "not valid TOML"),
    ],
)
def test_bad_rig_files_name_file_and_key(tmp_path: Path, edit, message: str) -> None:
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(ConfigError) as info:
        load_rig_file(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_two_names_of_one_serial_device_are_a_duplicated_port(tmp_path: Path) -> None:
    """A by-id link and the tty it points to are one adapter: agent 2's commands would move agent 1's gripper."""
    (tmp_path / "ttyUSB0").touch()
    link = tmp_path / "usb-FTDI_FT230X_DA1B2C3D-if00-port0"
    link.symlink_to(tmp_path / "ttyUSB0")
    text = GOOD.replace('tcp = "192.168.1.10:54321"', f'port = "{tmp_path / "ttyUSB0"}"').replace(
        'port = "/dev/ttyUSB0"', f'port = "{link}"'
    )
    with pytest.raises(ConfigError, match="which reach the same device") as info:
        load_rig_file(write(tmp_path, text))
    assert "agent1.gripper" in str(info.value) and "agent2.gripper" in str(info.value)


@pytest.mark.parametrize("spelling", ["localhost", "127.1", "127.0.0.1", "LOCALHOST"])
def test_two_spellings_of_one_socket_are_a_duplicated_port(tmp_path: Path, spelling: str) -> None:
    text = GOOD.replace('port = "/dev/ttyUSB0"', 'tcp = "127.0.0.1:54321"').replace(
        'tcp = "192.168.1.10:54321"', f'tcp = "{spelling}:54321"')
    with pytest.raises(ConfigError, match="agent1.gripper and agent2.gripper both use"):
        load_rig_file(write(tmp_path, text))


def test_two_grippers_with_one_serial_are_refused(tmp_path: Path) -> None:
    text = GOOD.replace('model = "2F-85"', 'model = "2F-85"\nserial = "GR-1"').replace(
        'model = "2F-140"', 'model = "2F-140"\nserial = "GR-1"')
    with pytest.raises(ConfigError, match="both name serial GR-1"):
        load_rig_file(write(tmp_path, text))


# ------------------------------------------------------------------ a gripper named on the command line
NAMED_RIG = """
[agent1.gripper]
tcp = "127.0.0.1:{port}"
min_opening_mm = 20.0
[agent1.sensor]
serial = "AAAA-AAAA"
[agent2.gripper]
port = "{tty}"
serial = "GR-0002"
min_opening_mm = 12.0
[agent2.sensor]
serial = "BBBB-BBBB"
"""


@pytest.fixture
def named_rig(tmp_path: Path) -> Path:
    (tmp_path / "ttyUSB3").touch()
    (tmp_path / "by-id").mkdir()
    (tmp_path / "by-id" / "usb-FTDI_FT230X_DQ00XYZ-if00-port0").symlink_to(tmp_path / "ttyUSB3")
    (tmp_path / "gripkit.toml").write_text(NAMED_RIG.format(port=5020, tty=tmp_path / "ttyUSB3"))
    return tmp_path


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "127.1", "LocalHost", "0x7f000001", "2130706433"])
def test_any_spelling_of_the_rig_files_socket_gets_its_limits(named_rig: Path, host: str) -> None:
    from gripkit.rig.assembly import name_gripper

    named = name_gripper(port=None, tcp=f"{host}:5020", slave_id=9, baud=115200, cwd=named_rig)
    assert (named.agent, named.rig_file, named.config.limits.min_opening_mm) == (1, named_rig / "gripkit.toml", 20)
    assert named.config.tcp == (host, 5020), "opened as given"
    named.check_may_move(no_limits=False)


def test_a_serial_link_gets_the_limits_of_the_tty_it_names(named_rig: Path) -> None:
    from gripkit.rig.assembly import name_gripper

    link = named_rig / "by-id" / "usb-FTDI_FT230X_DQ00XYZ-if00-port0"
    named = name_gripper(port=str(link), tcp=None, slave_id=9, baud=115200, cwd=named_rig)
    assert (named.agent, named.config.limits.min_opening_mm, named.config.serial) == (2, 12.0, "GR-0002")
    by_serial = name_gripper(port="/dev/ttyUSB9", tcp=None, slave_id=9, baud=115200, serial="GR-0002",
                             cwd=named_rig)
    assert (by_serial.agent, by_serial.config.limits.min_opening_mm) == (2, 12.0), "the serial finds its entry"


def test_a_gripper_no_rig_file_names_moves_only_with_no_limits(named_rig: Path) -> None:
    from gripkit.errors import LimitError
    from gripkit.rig.assembly import name_gripper

    for tcp in ("127.0.0.1:5021", "127.0.0.2:5020"):  # another port, another host
        named = name_gripper(port=None, tcp=tcp, slave_id=9, baud=115200, cwd=named_rig)
        assert named.agent is None and named.config.limits.min_opening_mm == 0.0
        with pytest.raises(LimitError, match=f"no rig file names the gripper at tcp://{tcp} .*lift the limits"):
            named.check_may_move(no_limits=False)
        named.check_may_move(no_limits=True)
    other_slave = name_gripper(port=None, tcp="localhost:5020", slave_id=5, baud=115200, cwd=named_rig)
    assert other_slave.agent is None
    nothing = name_gripper(port=None, tcp="localhost:5020", slave_id=9, baud=115200, cwd=named_rig / "by-id")
    with pytest.raises(LimitError, match="no rig file names"):
        nothing.check_may_move(no_limits=False)


def test_what_contradicts_the_matching_entry_is_refused(named_rig: Path) -> None:
    from gripkit.rig.assembly import name_gripper

    rig = named_rig / "gripkit.toml"
    with pytest.raises(UsageError, match="the given model 2F-140 contradicts rig file .* a 2F-85"):
        name_gripper(port=None, tcp="localhost:5020", slave_id=9, baud=115200, model="2F-140", cwd=named_rig)
    with pytest.raises(UsageError, match="the given serial GR-9 contradicts rig file .* serial GR-0002"):
        name_gripper(port=str(named_rig / "ttyUSB3"), tcp=None, slave_id=9, baud=115200, serial="GR-9",
                     cwd=named_rig)
    with pytest.raises(UsageError, match="matches both grippers"):
        name_gripper(port=None, tcp="127.1:5020", slave_id=9, baud=115200, serial="GR-0002", cwd=named_rig)
    with pytest.raises(UsageError, match=f"rig file {rig} names no gripper at tcp://localhost:5021"):
        name_gripper(port=None, tcp="localhost:5021", slave_id=9, baud=115200, rig_file=rig)


def test_missing_rig_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_rig_file(tmp_path / "nope.toml")


def test_no_rig_file_never_falls_back_to_simulation(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no rig to run on: give a rig file, or use the simulated rig"):
        resolve_rig_file(None, cwd=tmp_path)
    (tmp_path / "gripkit.toml").write_text(GOOD)
    assert resolve_rig_file(None, cwd=tmp_path) == tmp_path / "gripkit.toml"


def test_sensors_are_numbered_by_the_rig_file_where_there_is_one(tmp_path: Path) -> None:
    assert rig_file_if_any(None, cwd=tmp_path) is None and sensor_agents(None, cwd=tmp_path) == {}
    given = write(tmp_path, GOOD.replace('"28J3-CWXU"', '"28J3-XXXX"'))
    (tmp_path / "gripkit.toml").write_text(GOOD)
    assert sensor_agents(None, cwd=tmp_path) == {"28J3-CWXU": 1, "28J3-ABCD": 2}, "./gripkit.toml"
    assert sensor_agents(given, cwd=tmp_path) == {"28J3-XXXX": 1, "28J3-ABCD": 2}, "--rig wins"
    with pytest.raises(ConfigError, match="does not exist"):
        sensor_agents(tmp_path / "nope.toml")


def test_drafted_rig_file_loads(tmp_path: Path) -> None:
    text = draft_rig_file(["/dev/ttyUSB0", "/dev/ttyUSB1"], ["28J3-CWXU", "28J3-ABCD"])
    rig = load_rig_file(write(tmp_path, text))
    assert [g.port for g in rig.grippers] == ["/dev/ttyUSB0", "/dev/ttyUSB1"]
    assert rig.grippers[0].limits.min_opening_mm == 6.0
    assert text.count("not a stable name") == 2
    stable = draft_rig_file(["/dev/serial/by-id/usb-FTDI_FT230X_DA1B2C3D-if00-port0"], [])
    assert "not a stable name" not in stable
    assert text.startswith("# gripkit rig file, drafted by gripkit.rig.config. Check every value")
    by_command = draft_rig_file([], [], drafted_by="`gripkit devices --write-rig`")
    assert by_command.startswith("# gripkit rig file, drafted by `gripkit devices --write-rig`. Check every value")


def test_a_rig_gripper_uses_its_stored_calibration_so_the_limits_hold(tmp_path: Path) -> None:
    """Limits are mm, enforced through counts: a gripper whose fingers close at count 215 (not the nominal 230)
    must stop at the sensors' safe minimum only because the rig loads what `gripkit gripper calibrate` stored."""
    clock = SimClock()
    model = GripperModel("2F-85", clock, counts_open=6, counts_closed=215)
    limits = GripperLimits(min_opening_mm=6.0, max_opening_mm=85.0, max_speed_mm_s=150.0, max_force_pct=50.0)
    store = CalibrationStore(tmp_path / "calibration.json")
    with RobotiqEmulator(model) as emulator:
        host, port = emulator.serve_tcp()
        cfg = GripperConfig(port=None, tcp=(host, port), slave_id=9, baud=115200, model="2F-85", serial=None,
                            limits=limits)
        store.save(f"{host}:{port}:9", Calibration(6, 215), model="2F-85")  # the key `gripper calibrate` uses
        gripper = open_rig_gripper(cfg, 1, clock, store)
        try:
            assert gripper.calibration == Calibration(6, 215)
            assert gripper.describe()["calibration"] == {"counts_open": 6, "counts_closed": 215}
            gripper.activate()
            gripper.move_and_wait(limits.min_opening_mm, speed_mm_s=150.0)
            assert model.opening_mm() >= limits.min_opening_mm - 0.05
        finally:
            gripper.close()
        store.save(f"{host}:{port}:9", Calibration(6, 215), model="2F-140")
        with pytest.raises(ConfigError, match="measured on a 2F-140"):
            open_rig_gripper(cfg, 1, clock, store)


def test_a_serial_gripper_finds_a_calibration_stored_under_the_device_its_link_names(tmp_path: Path) -> None:
    from gripkit.rig.assembly import stored_calibration

    (tmp_path / "ttyUSB7").touch()
    link = tmp_path / "usb-FTDI_FT230X_DA1B2C3D-if00-port0"
    link.symlink_to(tmp_path / "ttyUSB7")
    limits = GripperLimits(6.0, 85.0, 50.0, 50.0)
    store = CalibrationStore(tmp_path / "calibration.json")
    by_link = GripperConfig(str(link), None, 9, 115200, "2F-85", None, limits)
    assert stored_calibration(by_link, store) is None
    store.save(f"{tmp_path / 'ttyUSB7'}:9", Calibration(4, 228), model="2F-85")
    assert stored_calibration(by_link, store) == Calibration(4, 228)
    store.save("GR-0001", Calibration(5, 226), model="2F-85")
    by_serial = GripperConfig(str(link), None, 9, 115200, "2F-85", "GR-0001", limits)
    assert stored_calibration(by_serial, store) == Calibration(5, 226)
