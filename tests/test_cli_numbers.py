"""Every number on the command line is range-checked before anything opens or moves: a bad value (zero,
negative, NaN, infinite, absurdly large) is one line naming the option and its allowed range, exit 2, never an
internal error, a device error or a run that never ends. Files are held to the same ranges."""

from __future__ import annotations

from pathlib import Path

import pytest

from gripkit.cli import main
from gripkit.commands._numbers import Span, check, check_range
from gripkit.control.defaults import LOOP_RATE
from gripkit.dataset.protocol import load_materials, load_protocol
from gripkit.errors import ConfigError, UsageError
from gripkit.rig.config import load_rig_file
from tests.test_protocol import BUILTIN_TEXT, MATERIALS_TEXT, replace_line, variant

NOWHERE = ["--port", "/dev/gripkit-no-such-port"]
"""A port that does not exist: a check that came after opening it would say so instead."""


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


BAD = [
    # gripper: every command's link settings, time-out and request
    (["gripper", "status", *NOWHERE, "--baud", "0"], "--baud must be a whole number in 1200..1000000 baud, got 0"),
    (["gripper", "status", *NOWHERE, "--baud", "-5"], "--baud must be a whole number in 1200..1000000 baud, got -5"),
    (["gripper", "status", *NOWHERE, "--baud", "99999999999999999999"],
     "--baud must be a whole number in 1200..1000000 baud, got 99999999999999999999"),
    (["gripper", "activate", *NOWHERE, "--baud", "300"],
     "--baud must be a whole number in 1200..1000000 baud, got 300"),
    (["gripper", "activate", *NOWHERE, "--timeout", "1e300"],
     "--timeout must be a number > 0 and <= 600 s, got 1e+300"),
    (["gripper", "activate", *NOWHERE, "--timeout", "nan"], "--timeout must be a number > 0 and <= 600 s, got nan"),
    (["gripper", "calibrate", *NOWHERE, "--timeout", "0"], "--timeout must be a number > 0 and <= 600 s, got 0.0"),
    (["gripper", "calibrate", *NOWHERE, "--baud", "0"], "--baud must be a whole number in 1200..1000000 baud, got 0"),
    (["gripper", "move", "--width", "30", *NOWHERE, "--timeout", "inf"],
     "--timeout must be a number > 0 and <= 600 s, got inf"),
    (["gripper", "move", "--width", "30", *NOWHERE, "--baud", "0"],
     "--baud must be a whole number in 1200..1000000 baud, got 0"),
    (["gripper", "move", "--width", "nan", *NOWHERE], "opening nan mm is outside the limits 0..85 mm"),
    (["gripper", "move", "--width", "30", "--speed", "inf", *NOWHERE], "--speed must be a number > 0 mm/s, got inf"),
    (["gripper", "move", "--width", "30", "--speed", "1e9", *NOWHERE],
     "speed 1000000000.0 mm/s is outside the limit 0..150 mm/s"),  # finite: the model's limit then refuses it
    (["gripper", "open", "--speed", "0", *NOWHERE], "--speed must be a number > 0 mm/s, got 0.0"),
    (["gripper", "move", "--width", "30", "--force-pct", "-1", *NOWHERE],
     "--force-pct must be a number in 0..100 %, got -1.0"),
    (["gripper", "close", "--force-pct", "nan", *NOWHERE], "--force-pct must be a number in 0..100 %, got nan"),
    (["gripper", "move", "--width", "30", "--force-pct", "101", *NOWHERE],
     "--force-pct must be a number in 0..100 %, got 101.0"),
    (["gripper", "open", *NOWHERE, "--slave-id", "0"], "--slave-id must be a whole number in 1..247, got 0"),
    (["gripper", "close", *NOWHERE, "--baud", "0"], "--baud must be a whole number in 1200..1000000 baud, got 0"),
    (["gripper", "status", *NOWHERE, "--model", "2F-58"], "--model must be one of 2F-85, 2F-140, got '2F-58'"),
    (["gripper", "status", "--port", "/dev/tty\x00USB0"],
     "the given serial port (--port) '/dev/tty\\x00USB0' contains the control character"),
    # sim
    (["sim", "gripper", "--stiffness", "nan"], "--stiffness must be a number > 0 and <= 10000 N/mm, got nan"),
    (["sim", "gripper", "--stiffness", "0"], "--stiffness must be a number > 0 and <= 10000 N/mm, got 0.0"),
    (["sim", "gripper", "--object-width", "inf"],
     "--object-width must be a number > 0 and <= 85 mm (the stroke), got inf"),
    (["sim", "gripper", "--slave-id", "248"], "--slave-id must be a whole number in 1..247, got 248"),
    (["sim", "gripper", "--tcp", "70000"], "--tcp must be a whole number in 0..65535, got 70000"),
    (["sim", "gripper", "--model", "2F-58"], "--model must be one of 2F-85, 2F-140, got '2F-58'"),
    (["sim", "snapshot", "--object", "wood_block", "--width", "38", "--out", "s.png", "--seed", "-1"],
     "--seed must be a whole number in 0..4294967295, got -1"),
    (["sim", "snapshot", "--object", "wood_block", "--width", "nan", "--out", "s.png"],
     "--width must be a number in 0..85 mm (the simulated 2F-85's stroke), got nan"),
    # collect
    (["collect", "--sim", "--material", "wood", "--seed", "-1"],
     "--seed must be a whole number in 0..4294967295, got -1"),
    (["collect", "--sim", "--material", "wood", "--trials", "100000000"],
     "--trials must be a whole number in 1..10000, got 100000000"),
    (["collect", "--sim", "--material", "wood", "--initial-width", "1e300", "--slip-width", "40"],
     "--initial-width must be a number > 0 and <= 300 mm, got 1e+300"),
    (["collect", "--sim", "--material", "wood", "--initial-width", "38", "--slip-width", "nan"],
     "--slip-width must be a number > 0 and <= 300 mm, got nan"),
    (["collect", "--sim", "--material", "wood", "--initial-width", "0", "--slip-width", "40"],
     "--initial-width must be a number > 0 and <= 300 mm, got 0.0"),
    (["collect", "--sim", "--material", "wood", "--trials", "0"], "--trials must be a whole number in 1..10000, got 0"),
    # weights
    (["weights", "init", "--kind", "single", "--out", "w.npz", "--seed", "99999999999"],
     "--seed must be a whole number in 0..4294967295, got 99999999999"),
    (["weights", "init", "--kind", "single", "--out", "w.npz", "--seed", "-1"],
     "--seed must be a whole number in 0..4294967295, got -1"),
    (["weights", "init", "--kind", "triple", "--out", "w.npz"],
     "--kind must be one of two-agent, single, got 'triple'"),
    # dataset export, view
    (["dataset", "export", "ds", "--format", "robomimic", "--out", "x.hdf5", "--seed", "-3"],
     "--seed must be a whole number in 0..4294967295, got -3"),
    (["view", "--sim", "--duration", "0"], "--duration must be a number > 0 and <= 86400 s, got 0.0"),
    (["view", "--sim", "--duration", "inf"], "--duration must be a number > 0 and <= 86400 s, got inf"),
    # evaluate: checked before a spec is built or a worker started
    (["evaluate", "--sim", "--hold", "inf"], "--hold must be a number > 0 and <= 86400 s, got inf"),
    (["evaluate", "--sim", "--grasp-timeout", "inf"], "--grasp-timeout must be a number > 0 and <= 600 s, got inf"),
    (["evaluate", "--sim", "--grasp-timeout", "nan"], "--grasp-timeout must be a number > 0 and <= 600 s, got nan"),
    (["evaluate", "--sim", "--runs", "100000000"], "--runs must be a whole number in 1..1000, got 100000000"),
    (["evaluate", "--sim", "--runs", "0"], "--runs must be a whole number in 1..1000, got 0"),
    (["evaluate", "--sim", "--seed", "-1"], "--seed must be a whole number in 0..4294967295, got -1"),
    (["evaluate", "--sim", "--jobs", "100000"], "--jobs must be a whole number in 1..256, got 100000"),
    # run-controller: an approach speed above the limit is refused, not clamped
    (["run-controller", "--sim", "--object", "banana", "--controller", "pd", "--seed", "-1"],
     "--seed must be a whole number in 0..4294967295, got -1"),
    (["run-controller", "--sim", "--object", "banana", "--controller", "pd", "--approach-speed", "1e9"],
     "--approach-speed 1e+09 mm/s is above agent 1 gripper's limit of"),
    (["run-controller", "--sim", "--object", "banana", "--controller", "pd", "--approach-speed", "5"],
     "--approach-speed 5 mm/s is below the 20 mm/s agent 1 gripper moves at the slowest"),
]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_number_is_one_line_naming_the_option_and_its_range(
    capsys, tmp_path: Path, monkeypatch, argv: list[str], message: str
) -> None:
    monkeypatch.chdir(tmp_path)  # no ./gripkit.toml, and nothing written where the tests run
    code, err = run(capsys, *argv)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("gripkit: error: ")
    assert message in err
    assert list(tmp_path.iterdir()) == []


def test_the_range_check_refuses_what_click_lets_through() -> None:
    check_range("--rate", 25.0, 1, 60, "Hz")
    check_range("--rate", None, 1, 60, "Hz")
    for bad in (0.0, -1.0, 1e6, float("nan"), float("inf"), True):
        with pytest.raises(UsageError, match=r"^--rate must be a number in 1\.\.60 Hz, got .*$"):
            check("--rate", bad, LOOP_RATE)
    with pytest.raises(UsageError, match="must be a whole number in 1..3"):
        check("--n", 1.5, Span(1, 3, integer=True))
    with pytest.raises(UsageError, match=r"must be a number > 0 and <= 0\.5 s, got 0$"):
        check_range("--t", 0, 0, 0.5, "s", low_open=True)


RIG = """
[agent1.gripper]
port = {port}
[agent1.sensor]
serial = {serial}
[agent2.gripper]
port = "/dev/ttyUSB1"
[agent2.sensor]
serial = "B"
"""


@pytest.mark.parametrize(
    ("port", "serial", "message"),
    [
        ('"/dev/ttyUSB0\\u0000x"', '"A"', "agent1.gripper.port '/dev/ttyUSB0\\x00x' contains the control character"),
        ('"/dev/tty\\u001bUSB0"', '"A"', "agent1.gripper.port '/dev/tty\\x1bUSB0' contains the control character"),
        ('"/dev/ttyUSB0"', '"A\\u0000"', "agent1.sensor.serial 'A\\x00' contains the control character"),
    ],
)
def test_a_control_character_in_a_rig_file_is_refused(tmp_path: Path, port: str, serial: str, message: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(port=port, serial=serial))
    with pytest.raises(ConfigError) as info:
        load_rig_file(path)
    assert message in str(info.value)


def test_weights_that_are_not_a_regular_file_say_so(capsys, tmp_path: Path) -> None:
    code, err = run(capsys, "weights", "info", "/dev/zero")
    assert code == 2 and err.count("\n") == 1, err
    assert "weights file /dev/zero is not a regular file (a device, FIFO or socket)" in err
    code, err = run(capsys, "weights", "info", str(tmp_path / "none.npz"))
    assert code == 2 and "does not exist" in err


def test_a_nul_in_the_rig_file_port_is_one_line_from_the_gripper_command(tmp_path: Path, capsys) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(port='"/dev/ttyUSB0\\u0000x"', serial='"A"'))
    code, err = run(capsys, "gripper", "--rig", str(path), "status", "--port", "/dev/ttyUSB1")
    assert code == 2 and err.count("\n") == 1
    assert "contains the control character '\\x00'" in err


@pytest.mark.parametrize(
    ("key", "line", "message"),
    [
        ("move_timeout_s", "move_timeout_s = 1e300", "motion.move_timeout_s must be a number > 0 and <= 600"),
        ("frame_timeout_s", "frame_timeout_s = 1e300", "motion.frame_timeout_s must be a number > 0 and <= 60"),
        ("step_speed_mm_s", "step_speed_mm_s = 1e9", "motion.step_speed_mm_s must be a number > 0 and <= 250"),
        ("start_width_mm", "start_width_mm = inf", "empty.start_width_mm must be a number > 0 and <= 300"),
        ("closing_step_mm", "closing_step_mm = 1e9", "empty.closing_step_mm must be a number > 0 and <= 50"),
    ],
)
def test_a_protocol_number_beyond_its_sane_range_is_refused(tmp_path: Path, key: str, line: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_protocol(variant(tmp_path, key, line))


def test_a_material_width_beyond_any_gripper_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text(replace_line(MATERIALS_TEXT, "initial_width_mm", "initial_width_mm = 1e300"))
    with pytest.raises(ConfigError, match=r"initial_width_mm must be a number > 0 and <= 300"):
        load_materials(path)


def test_the_built_in_protocol_still_loads() -> None:
    assert load_protocol(None).motion.move_timeout_s == 5.0
    assert "move_timeout_s" in BUILTIN_TEXT
