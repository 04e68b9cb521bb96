"""The README's Start here and first-hour commands, run as written (from a fresh folder, with this checkout's
gripkit for `.venv/bin/gripkit`): each must exit 0 and leave what it promises. `pip install` and `venv` steps are
this test environment's own set-up, so they are checked by what they install, not run."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def bash_blocks(section: str) -> list[str]:
    """The lines of the fenced bash blocks under a `## section` heading of the README."""
    text = README.read_text(encoding="utf-8")
    start = text.index(f"## {section}")
    end = text.find("\n## ", start + 3)
    body = text[start:end if end != -1 else len(text)]
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", body, flags=re.S):
        lines += [line.strip() for line in block.splitlines() if line.strip() and not line.strip().startswith("#")]
    return lines


def runnable(line: str) -> str:
    """The line with its venv and pip steps taken out and `.venv/bin/gripkit` as this interpreter's gripkit."""
    steps = [step.strip() for step in line.split("&&")]
    kept = [s for s in steps if not s.startswith(("python3 -m venv", ".venv/bin/pip", ".venv/bin/python -m pytest"))]
    gripkit = f"{shlex.quote(sys.executable)} -m gripkit"
    return " && ".join(s.replace(".venv/bin/gripkit", gripkit) for s in kept)


def test_start_here_and_the_first_hour_run_as_written(tmp_path: Path) -> None:
    """Every command of Start here (but the test command itself) and of the first hour exits 0, in order, in one
    fresh folder; then the files they promise are there."""
    commands = [runnable(line) for line in bash_blocks("Start here") + bash_blocks("The first hour")]
    commands = [c for c in commands if c]
    assert len(commands) >= 8, commands
    for command in commands:
        result = subprocess.run(["bash", "-c", command], cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert result.returncode == 0, f"{command}\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}"
    for made in ("demo-dataset/dataset.json", "banana.jsonl", "banana.png", "banana.rrd", "my-run/weights.npz"):
        assert (tmp_path / made).exists(), made


def test_the_readme_points_only_inside_the_repository() -> None:
    root = README.parent
    text = README.read_text(encoding="utf-8")
    assert "../" not in text
    for link in re.findall(r"\]\(([^)#]+)\)", text):
        if not link.startswith(("http://", "https://")):
            assert (root / link).exists(), link
