"""Every message names what happened: garbled replies are not silence, a gripper that stops answering is not
an "operational link", libpng says nothing of its own, warnings carry gripkit's prefix. The real driver over
the emulated gripper's real transports; real damaged PNG files; a real subprocess for what reaches fd 2."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from gripkit.cli import main
from gripkit.drivers.robotiq.driver import LinkState
from gripkit.errors import DeviceTimeout
from tests.test_robotiq_driver import Bench, bench, transport  # noqa: F401 - fixtures
from tests.test_validate import PNG, pristine, root  # noqa: F401 - fixtures


def test_replies_with_a_bad_crc_are_not_reported_as_silence(bench: Bench) -> None:  # noqa: F811
    bench.emulator.corrupt_replies(1000)
    with pytest.raises(DeviceTimeout) as info:
        bench.open(retries=1)
    message = str(info.value)
    assert "nothing answered" not in message
    assert "bytes came back but never a valid reply (bad CRC or garbled frames" in message


def test_a_bad_crc_mid_run_is_named_as_garbled(bench: Bench) -> None:  # noqa: F811
    gripper = bench.active(retries=1)
    bench.emulator.corrupt_replies(2)
    garbled = r"status read failed after 2 attempts: replies came back garbled \(bad CRC"
    with pytest.raises(DeviceTimeout, match=garbled):
        gripper.status()


def test_a_gripper_going_silent_mid_move_is_said_to_have_stopped_answering(bench: Bench) -> None:  # noqa: F811
    gripper = bench.active(retries=1)
    gripper.move(30.0)
    bench.emulator.go_silent()
    with pytest.raises(DeviceTimeout) as info:
        gripper.wait_motion()
    message = str(info.value)
    assert "link operational" not in message and "operational" not in message
    assert "the gripper stopped answering (no reply to any; it had answered before" in message
    assert gripper.link_state is LinkState.OPERATIONAL  # one failed exchange: not yet a faulted link
    for _ in range(2):
        with pytest.raises(DeviceTimeout) as info:
            gripper.status()
    assert "3 exchanges in a row failed: the link is reopened on the next request" in str(info.value)


_LOAD = """
import sys
from gripkit.dataset import load_png
from gripkit.errors import DataError
try:
    load_png(sys.argv[1])
except DataError as exc:
    print(exc)
"""


def _damage(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[60:200] = bytes(140)  # inside the image data: its CRC no longer matches
    path.write_bytes(bytes(data))


def test_a_damaged_png_is_one_message_and_libpng_prints_nothing(root: Path) -> None:  # noqa: F811
    _damage(root / PNG)
    result = subprocess.run([sys.executable, "-c", _LOAD, str(root / PNG)], capture_output=True, text=True)
    assert result.stderr == ""  # was "libpng error: IDAT: CRC error"
    assert result.stdout == f"{root / PNG}: damaged PNG (chunk 'IDAT' fails its CRC)\n"
    validated = subprocess.run(
        [sys.executable, "-m", "gripkit", "dataset", "validate", str(root)], capture_output=True, text=True
    )
    assert validated.returncode == 1 and validated.stderr == ""
    assert validated.stdout.splitlines()[0] == f"{root / PNG}: damaged PNG (chunk 'IDAT' fails its CRC)"


def test_warnings_of_the_packages_carry_the_gripkit_prefix(capsys) -> None:
    main(["--version"])  # the CLI sets up the warning line as it starts
    capsys.readouterr()
    logging.getLogger("gripkit.rig.assembly").warning(
        "%s (%s): no stored calibration,\n using the nominal counts", "gripper1", "/dev/ttyUSB0"
    )
    err = capsys.readouterr().err
    assert err == "gripkit: warning: gripper1 (/dev/ttyUSB0): no stored calibration, using the nominal counts\n"


def test_a_log_line_naming_a_setting_gets_its_flag_once(capsys, tmp_path: Path) -> None:
    """A library log line names settings in words (`extra={"settings": ...}`); the CLI's handlers (stderr and the
    log file) add each one's flag to the lines they write, the record stays in words."""
    log_file = tmp_path / "gripkit.log"
    main(["--log-file", str(log_file), "doctor", "--help"])  # the root options set up the handlers
    capsys.readouterr()
    records: list[logging.LogRecord] = []
    keep = logging.Handler()
    keep.emit = records.append  # type: ignore[method-assign]
    logging.getLogger("gripkit").addHandler(keep)
    try:
        logging.getLogger("gripkit.rig.assembly").warning("lifting the limits is not needed: %s names it", "rig.toml",
                                                          extra={"settings": ("lifting the limits",)})
    finally:
        logging.getLogger("gripkit").removeHandler(keep)
        main(["--version"])  # the next tests' handlers: no log file, whatever the asserts below say
    assert [r.getMessage() for r in records] == ["lifting the limits is not needed: rig.toml names it"]
    assert capsys.readouterr().err == "gripkit: warning: lifting the limits (--no-limits) is not needed: rig.toml " \
        "names it\n"
    assert log_file.read_text().rstrip().endswith("WARNING gripkit.rig.assembly: lifting the limits (--no-limits) "
                                                  "is not needed: rig.toml names it")
