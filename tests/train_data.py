"""Small simulated datasets for the training tests, recorded once per test session with `gripkit collect --sim`
(5 pairs per sub-trial) and shared by every training test module; and the CLI runner those tests use."""

from __future__ import annotations

from pathlib import Path

import pytest

from gripkit.cli import main
from gripkit.dataset.protocol import load_protocol

FAST = ["--epochs", "2", "--batch-size", "32", "--image-px", "48", "--threads", "1", "--early-stop", "0"]
"""A run that takes seconds: two epochs at 48 px on one thread, every epoch kept."""
_CACHE: dict[str, Path] = {}


def sim_data(factory: pytest.TempPathFactory) -> dict[str, Path]:
    """wood (4 trials) and empty (2 trials) recorded on the simulated rig, seed 3, once per session."""
    if not _CACHE:
        root = factory.mktemp("train-data")
        protocol = root / "five.toml"
        text = Path(load_protocol().source).read_text().replace("pairs_per_sub_trial = 25", "pairs_per_sub_trial = 5")
        protocol.write_text(text)
        for material, trials in (("wood", 4), ("empty", 2)):
            folder = root / material
            main(["collect", "--sim", "--material", material, "--trials", str(trials), "--seed", "3",
                  "--protocol", str(protocol), "--out", str(folder), "--quiet"])
            _CACHE[material] = folder
    return dict(_CACHE)


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """A CLI call in this process: (exit code, stdout, stderr)."""
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_error_line(err: str) -> str:
    """The one `gripkit: error:` line a failure prints (warnings and notes before it are allowed)."""
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith(("gripkit: note:",))]
    assert len(lines) == 1, err
    assert lines[0].startswith("gripkit: error: "), err
    assert "Traceback" not in err
    return lines[0]
