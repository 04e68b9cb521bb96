"""What the CLI says and where: results on stdout, progress and messages on stderr, logging flags."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import pytest

from gripkit.dataset.opening import open_dataset
from tests.test_cli_control import assert_one_line_error, run_in_process

COLLECT = ("collect", "--sim", "--material", "wood", "--trials", "2", "--seed", "3")


def test_collect_json_summary_is_what_the_dataset_holds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    code, stdout, err = run_in_process(capsys, *COLLECT, "--out", out, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["dataset"] == str(out) and summary["seed"] == 3
    dataset = open_dataset(out)
    assert [t["name"] for t in summary["trials"]] == dataset.trial_names() == ["trial_001", "trial_002"]
    for entry in summary["trials"]:
        trial = dataset.trial(entry["name"])
        subs = trial.sub_trials()
        assert entry["status"] == "complete" and entry["sub_trials_complete"] == entry["sub_trials"] == 4
        assert entry["initial_width_mm"] == trial.meta["initial_width_mm"]
        assert entry["labels_mm"] == [s.measured_slip_opening_mm for s in subs]
        assert entry["pairs"] == sum(len(s.frames) for s in subs)
        for sub, slip_frame in zip(subs, entry["first_slip_frames"], strict=True):
            flagged = [f.index for f in sub.frames if f.slip[sub.active_agent - 1]]
            assert slip_frame == (flagged[0] if flagged else None)
        assert any(f is not None for f in entry["first_slip_frames"])  # wood slips in the simulated routine
        assert entry["duration_s"] > 0 and entry["warnings"] == []


def run_with_stderr_on_a_terminal(args: list[str], stdout_file: Path, columns: int = 100) -> tuple[int, bytes]:
    """Run the CLI with stderr on a pseudo-terminal `columns` wide and stdout into a file: (exit code, what the
    terminal got)."""
    import fcntl
    import struct
    import termios

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = {**{k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}, "TERM": "xterm"}
    with stdout_file.open("wb") as stdout:
        proc = subprocess.Popen([sys.executable, "-m", "gripkit.cli", *args], stdout=stdout, stderr=follower,
                                stdin=subprocess.DEVNULL, env=env)
    os.close(follower)
    seen = b""
    while True:
        ready, _, _ = select.select([leader], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(leader, 65536)
            except OSError:  # the child closed its end
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    os.close(leader)
    return proc.wait(timeout=120), seen


def test_collect_draws_its_bars_on_the_terminal_and_keeps_stdout_clean(tmp_path: Path) -> None:
    code, terminal = run_with_stderr_on_a_terminal([*COLLECT, "--out", str(tmp_path / "ds")], tmp_path / "out.txt")
    assert code == 0, terminal.decode(errors="replace")
    stdout = (tmp_path / "out.txt").read_bytes()
    assert b"\x1b" not in stdout, "no terminal control codes in a redirected stdout"
    assert b"trial_001" in stdout and b"complete 4/4" in stdout  # the summary table, as plain text
    assert b"trial 2 of 2" in terminal and b"sub-trial" in terminal  # the overall and the sub-trial bar
    assert b"\x1b[" in terminal  # drawn live


def test_the_bars_keep_their_width_on_an_80_column_terminal(tmp_path: Path) -> None:
    """The per-frame readout (openings, rate, lost frames) sat in a column beside the bars and squeezed them to
    four characters at 80 columns; it is a line of its own under them now."""
    import re

    code, terminal = run_with_stderr_on_a_terminal([*COLLECT, "--out", str(tmp_path / "ds")], tmp_path / "out.txt",
                                                   columns=80)
    assert code == 0, terminal.decode(errors="replace")
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", terminal.decode(errors="replace"))
    rows = [line for line in re.split(r"[\r\n]+", text) if "sub-trial" in line]
    assert rows
    for row in rows:  # each sub-trial's bar, drawn beside its description (spaces are its unfilled part)
        bar = re.search(r"sub-trial \d+ +([━╸╺ ]+?) +\d+/\d+", row)
        assert bar and len(bar.group(1)) >= 25, row
    assert all(len(line.rstrip()) <= 80 for line in re.split(r"[\r\n]+", text))  # nothing wraps
    assert "openings" in text and "pairs/s" in text  # the readout is still shown, on its own line


def test_collect_without_a_terminal_writes_one_line_per_trial(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "gripkit.cli", *COLLECT, "--out", str(tmp_path / "ds")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines() == ["recording trial_001 (1 of 2)", "recording trial_002 (2 of 2)"]
    assert "\x1b" not in result.stdout + result.stderr
    quiet = subprocess.run([sys.executable, "-m", "gripkit.cli", "--quiet", *COLLECT, "--out", str(tmp_path / "q")],
                           capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr  # `gripkit --quiet`: its lines too


DEMO_RUN = ("run-controller", "--sim", "--object", "wood_block", "--hold", "0.2", "--grasp-timeout", "2", "--json")


def test_notes_show_by_default_and_quiet_hides_them(capsys: pytest.CaptureFixture[str]) -> None:
    _, _, err = run_in_process(capsys, *DEMO_RUN)
    assert "gripkit: note: no weights given: two-agent runs the shipped demo weights" in err
    _, _, quiet = run_in_process(capsys, "--quiet", *DEMO_RUN)
    assert "note:" not in quiet


def test_log_file_appends_every_message_with_a_timestamp(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "gripkit.log"
    log.write_text("an earlier session\n")
    run_in_process(capsys, "--log-file", log, "--quiet", *DEMO_RUN)
    text = log.read_text()
    assert text.startswith("an earlier session\n"), "appended, never overwritten"
    assert "NOTE gripkit.control.bundle.shipped: no weights given" in text  # --quiet hides it on stderr only


@pytest.mark.parametrize("where", ["missing/gripkit.log", "."])
def test_a_log_file_that_cannot_be_written_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    code, _, err = run_in_process(capsys, "--log-file", tmp_path / where, "devices")
    assert_one_line_error(code, err, "--log-file")


def test_weights_info_json_is_the_bundle(capsys: pytest.CaptureFixture[str]) -> None:
    from gripkit.control.bundle.shipped import demo_weights_path
    from gripkit.control.bundle.weights import load_weights

    path = demo_weights_path("two-agent")
    code, out, err = run_in_process(capsys, "weights", "info", path, "--json")
    assert code == 0, err
    info, bundle = json.loads(out), load_weights(path)
    assert info["kind"] == "two-agent" and info["horizon"] == bundle.horizon and info["dt_s"] == bundle.dt
    assert info["model_card"] == json.loads(json.dumps(bundle.model_card))
    assert info["arrays"]["A_f"] == list(bundle.A_f.shape) and info["encoder"]["onnx_bytes"] == len(bundle.encoder_onnx)
    assert info["model_card"]["validation"]["overall"]  # the metrics `weights info` prints as a table


@pytest.fixture(scope="module")
def one_trial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("progress") / "ds"
    result = subprocess.run([sys.executable, "-m", "gripkit.cli", "collect", "--sim", "--material", "wood", "--out",
                             str(out), "--seed", "1", "-q"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return out


@pytest.mark.parametrize(("command", "bar"), [("validate", b"checking images"), ("pack", b"packing trials")])
def test_validate_and_pack_show_a_bar_on_the_terminal_only(
    one_trial: Path, tmp_path: Path, command: str, bar: bytes
) -> None:
    extra = ["--out", str(tmp_path / "ds.h5")] if command == "pack" else []
    code, terminal = run_with_stderr_on_a_terminal(["dataset", command, str(one_trial), *extra], tmp_path / "out")
    assert code == 0, terminal.decode(errors="replace")
    assert bar in terminal
    stdout = (tmp_path / "out").read_bytes()
    assert b"\x1b" not in stdout and (b"ok:" in stdout or b"packed" in stdout)
    piped = subprocess.run([sys.executable, "-m", "gripkit.cli", "dataset", command, str(one_trial), *extra,
                            *(["--force"] if command == "pack" else [])], capture_output=True, timeout=120)
    assert piped.returncode == 0 and bar not in piped.stderr and b"\x1b" not in piped.stderr + piped.stdout


def test_the_root_quiet_draws_no_bar_on_a_terminal(one_trial: Path, tmp_path: Path) -> None:
    """`gripkit --quiet` promises only warnings and errors on stderr; the bars drew all the same."""
    code, terminal = run_with_stderr_on_a_terminal(["--quiet", "dataset", "validate", str(one_trial)],
                                                   tmp_path / "out")
    assert code == 0, terminal.decode(errors="replace")
    assert b"checking images" not in terminal and b"\x1b[" not in terminal, terminal
    assert b"ok:" in (tmp_path / "out").read_bytes()
