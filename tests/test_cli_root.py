"""The root command: help, version, and one-line errors for bad usage."""

import subprocess
import sys

from gripkit import __version__


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gripkit.cli", *args], capture_output=True, text=True)


def test_version() -> None:
    result = run("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"gripkit {__version__}"


def test_help_lists_commands() -> None:
    result = run("--help")
    assert result.returncode == 0
    assert "Usage" in result.stdout


def test_unknown_option_is_one_line_and_nonzero() -> None:
    result = run("--bogus")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "--bogus" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_group_without_a_command_shows_its_help_and_no_empty_error() -> None:
    for args in ((), ("weights",)):
        result = run(*args)
        assert result.returncode == 2
        assert "Usage" in result.stdout and "Commands" in result.stdout
        assert result.stderr == "", result.stderr


def test_control_characters_of_a_path_never_reach_the_terminal(tmp_path) -> None:
    """An ESC in a file name (a terminal escape sequence: colours, a moved cursor, a retitled window) is shown as
    its escape in error and warning lines, never written raw."""
    hostile = tmp_path / "w\x1b[2J\x1b]0;owned\x07\u202e.npz"
    result = run("weights", "info", str(hostile))
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "\x1b" not in result.stderr and "\x07" not in result.stderr and "\u202e" not in result.stderr
    assert "w\\x1b[2J\\x1b]0;owned\\x07\\u202e.npz does not exist" in result.stderr
    warned = run("gripper", "close", "--no-limits", "--tcp", "bad\x1bhost:1")
    assert "\x1b" not in warned.stderr and "bad\\x1bhost" in warned.stderr, warned.stderr


def test_printable_line_keeps_text_and_escapes_the_rest() -> None:
    from gripkit.console import printable_line

    assert printable_line("Grifftest: Öffnung 12,5 mm  \n ok") == "Grifftest: Öffnung 12,5 mm ok"
    assert printable_line("a\x00b\x7fc\x9bd") == "a\\x00b\\x7fc\\x9bd"


def test_help_loads_nothing_heavy() -> None:
    """`gripkit --help` stays light: a package face that loads its whole package (the dataset's did, through the
    target rule's names the train options read) brings numpy and the writer into every `--help`; the protocol
    module (collect's widths), the bounded reader (completion) and the atomic write (`--dpi`) are a command's."""
    code = (
        "import atexit, sys\n"
        "heavy = ('numpy', 'onnxruntime', 'osqp', 'torch', 'h5py', 'cv2', 'gripkit.dataset.writer',\n"
        "         'gripkit.dataset.protocol', 'gripkit.files.safe_read', 'gripkit.files.atomic')\n"
        "atexit.register(lambda: print('loaded:', sorted(m for m in heavy if m in sys.modules)))\n"
        "from gripkit.cli import main\n"
        "main(['--help'])\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip().splitlines()[-1] == "loaded: []", proc.stdout[-500:] + proc.stderr[-500:]
