"""Two runs writing one output, and readers beside a running collection, with real processes: an export or a pack
claims its `--out` (a lock beside it) so the second run is refused in one line naming the first and deletes
nothing of it; a forced replacement happens only once the new output is complete; `validate` and `pack` beside
a collection say that it is writing instead of listing its files in flight; a folder a collection was killed in
while creating it (only `.lock` and `.dataset.json.tmp`) is started fresh, saying so.

The first run is frozen (SIGSTOP) at the moment its half-written output appears, so the second always meets it
in flight.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import h5py
import pytest

from gripkit.dataset import DATASET_FILE, LOCK_FILE
from tests.test_collect_sim import assert_one_line_error, collect_in_process, gripkit

BUILDER = Path(__file__).with_name("dataset_builder.py")


@pytest.fixture(scope="module")
def two(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two recorded datasets (wood, gel): each export says which one it holds."""
    folder = tmp_path_factory.mktemp("two")
    collect_in_process(folder / "wood", "wood", trials=2)
    collect_in_process(folder / "gel", "gel", trials=2)
    return folder / "wood", folder / "gel"


def start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "gripkit.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def frozen_when(process: subprocess.Popen[str], path: Path, timeout_s: float = 120) -> None:
    """SIGSTOP `process` as soon as `path` exists (its output half-written)."""
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.001)
    os.kill(process.pid, signal.SIGSTOP)


@pytest.fixture
def runs() -> Iterator[list[subprocess.Popen[str]]]:
    started: list[subprocess.Popen[str]] = []
    yield started
    for process in started:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGCONT)
            process.kill()
        process.communicate()


def finish(process: subprocess.Popen[str]) -> subprocess.CompletedProcess[str]:
    os.kill(process.pid, signal.SIGCONT)
    stdout, stderr = process.communicate(timeout=300)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def source_of(export: Path) -> str:
    with h5py.File(export, "r") as h5:
        return json.loads(h5["data"].attrs["env_args"])["env_kwargs"]["source"]


@pytest.mark.parametrize("force", [False, True])
def test_a_second_export_to_one_out_is_refused_and_deletes_nothing(
    two: tuple[Path, Path], tmp_path: Path, runs: list, force: bool
) -> None:
    wood, gel = two
    out = tmp_path / "rm.hdf5"
    flag = ("--force",) if force else ()
    first = start("dataset", "export", wood, "--format", "robomimic", "--out", out, *flag)
    runs.append(first)
    partial = tmp_path / ".rm.hdf5.partial"
    frozen_when(first, partial)
    second = gripkit("dataset", "export", gel, "--format", "robomimic", "--out", str(out), *flag)
    assert second.returncode == 5
    assert_one_line_error(second, f"{out}: another gripkit run (pid {first.pid}) is writing this output")
    assert partial.exists() and not out.exists(), "the second run touched the first's export in flight"
    done = finish(first)
    assert done.returncode == 0, done.stderr
    assert f"of {wood} as robomimic into {out}" in done.stdout and source_of(out) == str(wood)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rm.hdf5"]


def test_a_forced_replacement_happens_only_once_the_new_export_is_complete(
    two: tuple[Path, Path], tmp_path: Path, runs: list
) -> None:
    wood, gel = two
    out = tmp_path / "rm.hdf5"
    assert gripkit("dataset", "export", wood, "-f", "robomimic", "-o", str(out)).returncode == 0
    before = out.read_bytes()
    killed = start("dataset", "export", gel, "--format", "robomimic", "--out", out, "--force")
    runs.append(killed)
    frozen_when(killed, tmp_path / ".rm.hdf5.partial")
    killed.kill()  # kill -9 with the new export half-written: the old one stays whole
    killed.communicate()
    assert out.read_bytes() == before
    again = gripkit("dataset", "export", gel, "-f", "robomimic", "-o", str(out), "--force")
    assert again.returncode == 0, again.stderr  # the dead run's claim went with it; its leftovers are removed
    assert source_of(out) == str(gel) and sorted(p.name for p in tmp_path.iterdir()) == ["rm.hdf5"]


def test_a_second_pack_to_one_out_is_refused_and_the_first_completes(
    two: tuple[Path, Path], tmp_path: Path, runs: list
) -> None:
    wood, gel = two
    out = tmp_path / "ds.h5"
    first = start("dataset", "pack", wood, "--out", out)
    runs.append(first)
    frozen_when(first, tmp_path / ".ds.h5.tmp")
    second = gripkit("dataset", "pack", str(gel), "--out", str(out))
    assert second.returncode == 5
    assert_one_line_error(second, f"{out}: another gripkit run (pid {first.pid}) is writing this output")
    assert (tmp_path / ".ds.h5.tmp").exists()
    done = finish(first)
    assert done.returncode == 0 and f"into {out}" in done.stdout, done.stderr
    with h5py.File(out, "r") as h5:
        assert set(h5["index/material"].asstr()[()]) == {"wood"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds.h5"]


def test_validate_and_pack_beside_a_running_collection_say_it_is_writing(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    writer = subprocess.Popen([sys.executable, str(BUILDER), str(root)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout is not None
        for _ in range(30):  # well into a sub-trial: files in flight
            assert writer.stdout.readline()
        for args, doing in ((("dataset", "validate", str(root)), "validate"),
                            (("dataset", "pack", str(root), "--out", str(tmp_path / "p.h5")), "pack")):
            result = gripkit(*args)
            assert result.returncode == 5 and result.stdout == ""
            assert_one_line_error(result, f"{root}: a collection is writing this dataset (pid {writer.pid}); "
                                          f"{doing} it once it has finished")
    finally:
        writer.kill()
        writer.wait()
    after = gripkit("dataset", "validate", str(root))
    assert after.returncode == 0 and after.stdout.startswith("ok: "), after.stdout  # what a kill left: notes


@pytest.mark.parametrize("resume", [False, True])
def test_a_folder_killed_while_created_is_started_fresh_saying_so(tmp_path: Path, resume: bool) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    (out / LOCK_FILE).write_text("4242\n")
    (out / f".{DATASET_FILE}.tmp").write_text('{"format": "gripkit-slip')  # killed mid-write
    result = gripkit("collect", "--sim", "-m", "wood", "--trials", "1", "--out", str(out),
                     *(("--resume",) if resume else ()))
    assert result.returncode == 0, result.stderr
    said = [line for line in result.stderr.splitlines() if "killed while creating it" in line]
    wanted = "nothing to resume, starting the dataset fresh" if resume else ": starting the dataset fresh"
    assert len(said) == 1 and said[0].startswith("gripkit: note: ") and said[0].endswith(wanted), result.stderr
    assert f"(.lock, .{DATASET_FILE}.tmp)" in said[0]
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE, DATASET_FILE, "trial_001"]
    assert gripkit("dataset", "validate", str(out)).returncode == 0
