"""`gripkit setup udev`, `gripkit doctor` against a fake /sys and /dev, shell completion and flag help."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gripkit.commands._flags import with_flags
from gripkit.commands.completion import materials, object_list, objects, ports_under, trials
from gripkit.commands.doctor import written
from gripkit.errors import UsageError
from gripkit.host.doctor import Host, run_checks
from gripkit.host.udev import LATENCY_RULE, udev_rules, write_rules
from tests.test_cli_control import run_in_process as run

BY_ID = "usb-FTDI_USB-RS485_Cable_FT1A2B3C-if00-port0"
MINI = "usb-GelSight_Inc_GelSight_Mini_R0B_28J3-CWXU_28J3CWXU-video-index0"
MINI_2 = "usb-GelSight_Inc_GelSight_Mini_R0B_28J3-ABCD_28J3ABCD-video-index0"




def test_rules_set_the_latency_timer_and_name_each_device_by_serial() -> None:
    text = udev_rules([("/dev/ttyUSB0", "FT1A2B3C"), ("/dev/ttyUSB1", 'bad"serial')],
                      [("28J3-CWXU", f"/dev/v4l/by-id/{MINI}")])
    lines = text.splitlines()
    assert LATENCY_RULE in lines and 'ATTR{latency_timer}="1"' in LATENCY_RULE
    assert ('SUBSYSTEM=="tty", ATTRS{idVendor}=="0403", ATTRS{serial}=="FT1A2B3C", '
            'SYMLINK+="gripkit-gripper-FT1A2B3C"') in lines
    assert ('SUBSYSTEM=="video4linux", ENV{ID_SERIAL}=="GelSight_Inc_GelSight_Mini_R0B_28J3-CWXU_28J3CWXU", '
            'ATTR{index}=="0", SYMLINK+="gripkit-mini-28J3-CWXU"') in lines
    assert not any('bad"serial' in line for line in lines if not line.startswith("#")), "no quote inside a rule"
    assert "no FTDI adapter was plugged in" in udev_rules([], [])


def test_the_system_rules_folder_needs_root_and_says_both_ways_out(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"needs root: rerun with sudo or write the rules elsewhere$") as refused:
        write_rules("x\n", Path("/etc/udev/rules.d/99-gripkit.rules"), force=False, euid=1000)
    assert with_flags(refused.value).endswith("or write the rules elsewhere (--out FILE)"), "the CLI adds the flag"
    target = tmp_path / "99-gripkit.rules"
    write_rules("rules\n", target, force=False, euid=1000)
    assert target.read_text() == "rules\n"
    with pytest.raises(UsageError, match=f"cannot write {target}: it already exists"):
        write_rules("new\n", target, force=False, euid=1000)
    write_rules("new\n", target, force=True, euid=1000)
    assert target.read_text() == "new\n"


def test_setup_udev_prints_or_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "setup", "udev", "--dry-run")
    assert code == 0 and LATENCY_RULE in out.splitlines()
    assert out.startswith("# gripkit: udev rules for a bi-manual Robotiq 2F + GelSight Mini rig (written by "
                          "`gripkit setup udev`)."), "the command names itself in the file it writes"
    assert "(written by gripkit.host.udev)." in udev_rules([], []), "called from Python: the module wrote it"
    code, out, _ = run(capsys, "setup", "udev", "--out", tmp_path / "g.rules")
    assert code == 0 and LATENCY_RULE in (tmp_path / "g.rules").read_text() and "sudo cp" in out
    code, _, err = run(capsys, "setup", "udev", "--out", tmp_path / "missing" / "g.rules")
    assert code == 2 and err.count("\n") == 1 and "does not exist" in err


def fake_machine(root: Path, *, latency: str = "1", minis: tuple[str, ...] = (MINI, MINI_2)) -> None:
    for tty, value in (("ttyUSB0", latency), ("ttyUSB1", "1")):
        (root / "sys/bus/usb-serial/devices" / tty).mkdir(parents=True)
        (root / "sys/bus/usb-serial/devices" / tty / "latency_timer").write_text(f"{value}\n")
        (root / "dev" / tty).parent.mkdir(parents=True, exist_ok=True)
        (root / "dev" / tty).write_text("")
    (root / "dev/serial/by-id").mkdir(parents=True)
    os.symlink("../../ttyUSB0", root / "dev/serial/by-id" / BY_ID)
    (root / "dev/v4l/by-id").mkdir(parents=True)
    for number, mini in enumerate(minis):
        (root / f"dev/video{2 * number}").write_text("")
        os.symlink(f"../../video{2 * number}", root / "dev/v4l/by-id" / mini)


def rig_file(path: Path, calibrated_serial: str = "GR-1") -> Path:
    path.write_text(f"""
[agent1.gripper]
port = "/dev/serial/by-id/{BY_ID}"
serial = "{calibrated_serial}"
[agent1.sensor]
serial = "28J3-CWXU"
[agent2.gripper]
port = "/dev/ttyUSB1"
[agent2.sensor]
serial = "28J3-ABCD"
""")
    return path


def test_doctor_on_a_well_set_up_machine_says_ok_on_every_line(tmp_path: Path) -> None:
    fake_machine(tmp_path / "root")
    calibration = tmp_path / "calibration.json"
    counts = {"counts_open": 3, "counts_closed": 230}
    calibration.write_text(json.dumps({"version": 1, "grippers": {"GR-1": counts, "/dev/ttyUSB1:9": counts}}))
    rig = rig_file(tmp_path / "rig.toml")
    host = Host(root=tmp_path / "root", groups=frozenset({"dialout", "video", "users"}), root_user=False,
                calibration_file=calibration)
    checks = run_checks(host, rig)
    assert all(c.ok for c in checks), [c.line() for c in checks]
    names = [c.name for c in checks]
    assert names[:4] == ["group dialout", "group video", "ttyUSB0 latency timer", "ttyUSB1 latency timer"]
    assert "agent 1 gripper calibration" in names and "agent 2 sensor" in names


def test_doctor_names_each_problem_with_its_fix(tmp_path: Path) -> None:
    fake_machine(tmp_path / "root", latency="16", minis=(MINI,))
    host = Host(root=tmp_path / "root", groups=frozenset({"dialout"}), root_user=False,
                calibration_file=tmp_path / "none.json")
    checks = {c.name: c for c in run_checks(host, rig_file(tmp_path / "rig.toml")) if not c.ok}
    lines = {name: check.line(*written(check)) for name, check in checks.items()}
    assert "sudo usermod -aG video $USER" in lines["group video"]
    assert "16 ms" in lines["ttyUSB0 latency timer"] and "echo 1 | sudo tee" in lines["ttyUSB0 latency timer"]
    assert lines["ttyUSB0 latency timer"].endswith("; for good: sudo gripkit setup udev")
    assert lines["agent 1 gripper calibration"].endswith(
        f"fix: gripkit gripper calibrate --port /dev/serial/by-id/{BY_ID} with empty jaws"), "a command line to copy"
    assert checks["agent 1 gripper calibration"].line().endswith(
        f"fix: calibrate the gripper (a serial port /dev/serial/by-id/{BY_ID}) with empty jaws"), "the library's words"
    assert "28J3-ABCD not found" in lines["agent 2 sensor"]
    assert set(lines) == {"group video", "ttyUSB0 latency timer", "agent 1 gripper calibration",
                          "agent 2 gripper calibration", "agent 2 sensor"}
    bad = tmp_path / "bad.toml"
    bad.write_text("[agent1\n")
    (check,) = [c for c in run_checks(host, bad) if c.name == "rig file"]
    assert not check.ok and "not valid TOML" in check.detail
    empty = Host(root=tmp_path / "nothing", groups=frozenset(), root_user=False, calibration_file=tmp_path / "n")
    assert "none found under" in next(c.line() for c in run_checks(empty, bad) if c.name == "FTDI adapters")


def test_doctor_exits_1_with_a_problem_and_prints_one_line_per_check(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "doctor", "--rig", tmp_path / "missing.toml")
    assert code == 1 and err == ""
    lines = out.splitlines()
    assert all(line.startswith(("ok ", "problem ")) for line in lines[:-1]) and "problem(s)" in lines[-1]
    assert any(f"fix: check the path, or draft one: gripkit devices --write-rig {tmp_path / 'missing.toml'}" in line
               for line in lines)


def test_doctor_prints_the_flags_and_commands_a_check_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """A check's detail may be a library error's line: the doctor's printer adds its settings' flags as the CLI's
    error line does; the library's line names them in words."""
    calibration = tmp_path / "calibration.json"
    calibration.write_text(json.dumps({"version": 1, "grippers": {
        "GR-1": {"counts_open": 0, "counts_closed": 255, "model": "2F-85"}}}))
    monkeypatch.setenv("GRIPKIT_CALIBRATION", str(calibration))
    code, out, _ = run(capsys, "doctor", "--rig", rig_file(tmp_path / "rig.toml"))
    (line,) = [line for line in out.splitlines() if line.startswith("problem  agent 1 gripper calibration")]
    assert code == 1 and "outside what a 2F-85 reads" in line
    assert "; calibrate it again with empty jaws (`gripkit gripper calibrate`); fix: gripkit gripper calibrate " in line
    host = Host(root=tmp_path, groups=frozenset(), root_user=False, calibration_file=calibration)
    (check,) = [c for c in run_checks(host, rig_file(tmp_path / "rig.toml")) if c.name == "agent 1 gripper calibration"]
    words = check.line()
    assert "calibrate it again with empty jaws; fix: calibrate the gripper (a serial" in words and "`" not in words
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(capsys, "doctor", "--json")
    (rig,) = [c for c in json.loads(out) if c["check"] == "rig file"]
    assert rig == {"check": "rig file", "ok": False, "detail": "not given a rig file (--rig RIG.toml) and no "
                   "./gripkit.toml", "fix": "gripkit devices --write-rig gripkit.toml, then edit it"}


def test_completers(tmp_path: Path) -> None:
    assert {"wood", "gel", "foam", "hard_rubber", "empty"} <= set(materials(None, ""))  # type: ignore[arg-type]
    assert "banana" in objects("ba") and all(name.startswith("p") for name in objects("p"))
    assert "banana,pvc_pipe" in object_list("banana,pv")
    (tmp_path / "ds" / "trial_001").mkdir(parents=True)
    (tmp_path / "ds" / "trial_002").mkdir()
    (tmp_path / "ds" / "dataset.json").write_text("{}")

    class Ctx:
        params = {"dataset": str(tmp_path / "ds")}

    assert trials(Ctx(), "") == ["trial_001", "trial_002"]  # type: ignore[arg-type]
    (tmp_path / "by-id").mkdir()
    (tmp_path / "by-id" / BY_ID).write_text("")
    assert str(tmp_path / "by-id" / BY_ID) in ports_under(tmp_path / "by-id", str(tmp_path))


def complete(words: str) -> list[str]:
    env = {**os.environ, "_GRIPKIT_COMPLETE": "complete_bash", "COMP_WORDS": words,
           "COMP_CWORD": str(len(words.split()) - (0 if words.endswith(" ") else 1))}
    result = subprocess.run([sys.executable, "-m", "gripkit.cli"], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout.split()


def test_the_shell_completes_materials_objects_and_trials(tmp_path: Path) -> None:
    assert "hard_rubber" in complete("gripkit collect --material ")
    assert complete("gripkit run-controller --object pv") == ["pvc_pipe"]
    (tmp_path / "trial_007").mkdir()
    assert complete(f"gripkit replay --dataset {tmp_path} ") == ["trial_007"]
    assert "--install-completion" in subprocess.run([sys.executable, "-m", "gripkit.cli", "--help"],
                                                    capture_output=True, text=True).stdout


def test_help_shows_flags_as_flags_within_80_columns() -> None:
    for command in (["replay"], ["plot"], ["doctor"], ["setup", "udev"], ["devices"]):
        result = subprocess.run([sys.executable, "-m", "gripkit.cli", *command, "--help"], capture_output=True,
                                text=True, env={**os.environ, "COLUMNS": "80", "TERM": "dumb"})
        assert result.returncode == 0, result.stderr
        assert "<bool>" not in result.stdout, result.stdout
        assert max(len(line) for line in result.stdout.splitlines()) <= 80
        assert "--force" in result.stdout or "--json" in result.stdout or "--dry-run" in result.stdout
