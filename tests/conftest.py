"""Shared fixtures: paths to the team's shared reference data, a real full disk, and simulated rigs."""

import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from gripkit.drivers.base import Rig

REPO = Path(__file__).resolve().parents[1]
LETAC_SAMPLE = REPO.parent / "shared" / "data" / "letac-sample"


@pytest.fixture
def letac_sample() -> Path:
    """The real GelSight frames beside the project; tests that need them skip where they are absent."""
    if not LETAC_SAMPLE.is_dir():
        pytest.skip("../shared/data/letac-sample is not present")
    return LETAC_SAMPLE


@pytest.fixture
def tiny_disk(tmp_path: Path):
    """A 2 MB tmpfs: a real full disk. Skipped where this process may not mount one."""
    mount = tmp_path / "disk"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    """Simulated rigs (seed 1) around the wood block unless another object is named, closed after the test: the
    closed loop's tests, serial and parallel."""
    from gripkit.sim.rig import build_sim_rig

    rigs: list[Rig] = []

    def build(object_name: str = "wood_block", **options: Any) -> Rig:
        rig = build_sim_rig(object_name, seed=1, **options)
        rigs.append(rig)
        return rig

    yield build
    for rig in rigs:
        rig.close()


@pytest.fixture(scope="session")
def wood_trial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One simulated wood trial of the built-in routine, recorded once and valid: never edit it (`wood_trial_copy`)."""
    from gripkit.dataset.validate import check_dataset
    from tests.test_collect_sim import collect_in_process

    out = tmp_path_factory.mktemp("wood") / "ds"
    collect_in_process(out, "wood", trials=1)
    assert check_dataset(out).problems == []
    return out


@pytest.fixture
def wood_trial_copy(wood_trial: Path, tmp_path: Path) -> Path:
    """A copy of `wood_trial` for one test to damage."""
    copy = tmp_path / "ds"
    shutil.copytree(wood_trial, copy)
    return copy
