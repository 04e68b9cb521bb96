"""`gripkit dataset info|validate|pack` end to end, in a subprocess, on a dataset written by the real writer."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from gripkit.dataset import DatasetWriter
from tests.dataset_builder import RIG, begin, downgrade_to_v1, small_protocol, write_sub_trial, write_trial


def gripkit(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *map(str, args)], capture_output=True, text=True, timeout=120
    )


@pytest.fixture
def root(tmp_path: Path) -> Path:
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    write_trial(writer, "wood", seed=1)
    write_trial(writer, "empty", seed=2)
    trial = begin(writer, "wood", seed=3)
    write_sub_trial(trial, 1, np.random.default_rng(3), pairs=2).abort("interrupted by the user (Ctrl-C)")
    trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
    writer.close()  # its lock held, the CLI would see a collection writing the dataset
    return tmp_path / "ds"


def test_info_prints_a_table_and_json(root: Path) -> None:
    result = gripkit("dataset", "info", root)
    assert result.returncode == 0, result.stderr
    rows = {line.split()[1]: line.split()[3:8:2] for line in result.stdout.splitlines() if line.startswith("│ ")}
    assert rows["wood"] == ["1", "1", "0"] and rows["empty"] == ["1", "0", "0"]
    assert "pairs     40 complete, 2 interrupted" in result.stdout
    assert "agent 2   gripper 2F-85 SIM-G2, sensor SIM-S2" in result.stdout
    summary = json.loads(gripkit("dataset", "info", root, "--json").stdout)
    assert summary["trials"] == 3 and summary["sub_trials"] == {"complete": 8, "interrupted": 1}


def test_info_says_the_format_and_that_format_1_is_relabelled(root: Path) -> None:
    lines = gripkit("dataset", "info", root).stdout.splitlines()
    assert "format    gripkit-slippage version 3" in lines
    assert any(line.startswith("labels    as stored: every agent's target is the sub-trial's observed slippage "
                               "opening S minus a margin of gripper counts (default 2; training with the target "
                               "rule paper (`gripkit train --target-rule paper`) trains on S itself)")
               for line in lines)
    downgrade_to_v1(root)
    result = gripkit("dataset", "info", root)
    assert result.returncode == 0, result.stderr
    assert "format    gripkit-slippage version 1" in result.stdout.splitlines()
    assert "labels    format 1, relabelled on load (the files give the stationary gripper its own opening)" in \
        result.stdout
    assert json.loads(gripkit("dataset", "info", root, "--json").stdout)["version"] == 1


def test_validate_passes_a_clean_dataset_with_notes(root: Path) -> None:
    result = gripkit("dataset", "validate", root)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines() == [
        "ok: 3 trials, 9 sub-trials, 42 pairs, 88 images checked; 2 note(s) (-v lists them)"
    ]
    verbose = gripkit("dataset", "validate", root, "-v").stdout.splitlines()
    assert verbose[0] == f"note: {root}/trial_003: interrupted: interrupted by the user (Ctrl-C)"
    assert len(verbose) == 3


def test_validate_adds_the_flag_a_note_names(root: Path) -> None:
    """A killed collection's leftover is a note saying what resuming does: the library says "resuming", the command
    that prints the note adds --resume (also in --json)."""
    (root / ".trial_004.partial").mkdir()
    from gripkit.dataset.validate import check_dataset

    (note,) = [n for n in check_dataset(root).notes if n.path == ".trial_004.partial"]
    assert note.what == "a trial being created when the collection was killed; resuming finalises it"
    verbose = gripkit("dataset", "validate", root, "-v").stdout.splitlines()
    assert f"note: {root}/.trial_004.partial: a trial being created when the collection was killed; resuming " \
        "(--resume) finalises it" in verbose
    notes = json.loads(gripkit("dataset", "validate", root, "--json").stdout)["notes"]
    assert {"path": ".trial_004.partial", "what": "a trial being created when the collection was killed; resuming "
            "(--resume) finalises it"} in notes


def test_validate_names_each_problem_and_exits_nonzero(root: Path) -> None:
    sub = next((root / "trial_001").glob("sub_2_*"))
    png = sorted(sub.glob("2_*.png"))[3]
    png.write_bytes(png.read_bytes()[:100])
    (root / "trial_002" / "trial.json").write_text("{")
    result = gripkit("dataset", "validate", root)
    assert result.returncode == 1
    lines = result.stdout.splitlines()
    assert lines == [
        f"{root}/trial_002/trial.json: broken JSON (Expecting property name enclosed in double quotes at line 1 "
        "column 2)",
        f"{png}: truncated PNG (no end chunk)",
        "2 problem(s): 3 trials, 9 sub-trials, 42 pairs, 88 images checked; 2 note(s) "
        "(-v lists them)",
    ]
    report = json.loads(gripkit("dataset", "validate", root, "--json").stdout)
    assert report["ok"] is False and [p["path"] for p in report["problems"]] == [
        "trial_002/trial.json", str(png.relative_to(root))
    ]


def test_pack_writes_beside_the_folder_by_default(root: Path, tmp_path: Path) -> None:
    result = gripkit("dataset", "pack", root)
    assert result.returncode == 0, result.stderr
    out = tmp_path / "ds.h5"
    assert result.stdout.startswith(f"packed 40 pairs of 3 trials into {out} (")
    with h5py.File(out, "r") as h5:
        assert h5["index/frame"].shape == (40,) and h5.attrs["format"] == "gripkit-slippage-h5"
    custom = json.loads(gripkit("dataset", "pack", root, "--out", tmp_path / "x.h5", "--include-interrupted",
                                "--json").stdout)
    assert custom["pairs"] == 42 and custom["out"] == str(tmp_path / "x.h5")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("info", "{tmp}/none"), "{tmp}/none: no such dataset folder or pack"),  # info reads a pack too
        (("validate", "{tmp}/none"), "{tmp}/none: no such dataset folder"),
        (("validate", "{tmp}"), "{tmp}: not a gripkit dataset (no dataset.json)"),
        (("pack", "{tmp}"), "{tmp}: not a gripkit dataset (no dataset.json)"),
    ],
)
def test_missing_or_foreign_folder_is_one_line(tmp_path: Path, args: tuple[str, str], message: str) -> None:
    result = gripkit("dataset", *(a.format(tmp=tmp_path) for a in args))
    assert result.returncode == 5
    assert result.stderr == f"gripkit: error: {message.format(tmp=tmp_path)}\n"
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_pack_of_a_broken_dataset_is_one_line(root: Path, tmp_path: Path) -> None:
    next((root / "trial_001").glob("sub_1_*/frames.json")).write_text("[]")
    result = gripkit("dataset", "pack", root, "--out", tmp_path / "x.h5")
    assert result.returncode == 5 and result.stderr.count("\n") == 1
    assert "1 validation problem(s), first: trial_001/sub_1_slip_19.50mm/frames.json: not a sub-trial" in result.stderr
    assert not (tmp_path / "x.h5").exists()
