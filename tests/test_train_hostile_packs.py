"""Hostile `.h5` packs given to `gripkit train`: whatever is missing, mistyped or declared larger than the file can
hold is one line and exit 5 before anything is allocated; frames smaller than the network's input are refused."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch", reason="the training extra (torch) is not installed")
h5py = pytest.importorskip("h5py")

from gripkit.cli import main  # noqa: E402
from tests.train_data import FAST, one_error_line, run, sim_data  # noqa: E402


@pytest.fixture(scope="module")
def pack(tmp_path_factory: pytest.TempPathFactory) -> Path:
    data = sim_data(tmp_path_factory)
    out = tmp_path_factory.mktemp("pack") / "wood.h5"
    main(["dataset", "pack", str(data["wood"]), "--out", str(out)])
    return out


def _first_sub(h5) -> tuple[str, object]:
    trial = sorted(h5["trials"])[0]
    sub = sorted(k for k in h5["trials"][trial] if k.startswith("sub_"))[0]
    return f"trials/{trial}/{sub}", h5["trials"][trial][sub]


def _replace(group, name: str, **dataset) -> None:
    del group[name]
    group.create_dataset(name, **dataset)


def _no_trials(h5) -> None:
    del h5["trials"]


def _no_material(h5) -> None:
    del h5["trials"][sorted(h5["trials"])[0]].attrs["material"]


def _garbage_json(h5) -> None:
    h5.attrs["dataset_json"] = "{not json"


def _deep_json(h5) -> None:
    h5.attrs["dataset_json"] = "[" * 50_000 + "]" * 50_000


def _status_a_number(h5) -> None:
    _first_sub(h5)[1].attrs["status"] = 7


def _no_images(h5) -> None:
    del _first_sub(h5)[1]["images_1"]


def _targets_of_another_shape(h5) -> None:
    _, sub = _first_sub(h5)
    _replace(sub, "target_mm", data=np.zeros((3, 2)))


def _declared_but_never_written(h5) -> None:
    """A full-size image stack declared, chunked and compressed, with not one chunk stored."""
    _, sub = _first_sub(h5)
    frames = sub["images_1"].shape[0]
    _replace(sub, "images_1", shape=(frames, 960, 1280, 3), dtype=np.uint8, chunks=(1, 960, 1280, 3),
             compression="gzip")


def _frames_no_sensor_has(h5) -> None:
    """40000×40000 frames declared (4.8 GB each): refused from the header, never read."""
    _, sub = _first_sub(h5)
    frames = sub["images_1"].shape[0]
    _replace(sub, "images_1", shape=(frames, 40_000, 40_000, 3), dtype=np.uint8, chunks=(1, 64, 64, 3),
             compression="gzip")


def _billions_of_frames(h5) -> None:
    _, sub = _first_sub(h5)
    _replace(sub, "commanded_opening_mm", shape=(2_000_000_000, 2), dtype=np.float64, chunks=(4096, 2),
             compression="gzip")


CASES: list[tuple[Callable, str]] = [
    (_no_trials, "trials: missing group"),
    (_no_material, "attribute 'material' is missing"),
    (_garbage_json, "attribute 'dataset_json' is not JSON"),
    (_deep_json, "nested too deep"),
    (_status_a_number, "attribute 'status' is int, not str"),
    (_no_images, "images_1: missing array"),
    (_targets_of_another_shape, r"target_mm: shape \(3, 2\), expected"),
    (_declared_but_never_written, r"images_1: declares \d+ bytes but stores 0"),
    (_frames_no_sensor_has, r"images_1: declares \d{11,} bytes but stores 0"),
    (_billions_of_frames, "commanded_opening_mm: declares 32000000000 bytes but stores 0"),
]


@pytest.mark.parametrize(("damage", "words"), CASES, ids=[c[0].__name__.strip("_") for c in CASES])
def test_a_hostile_pack_is_one_line_exit_5(
    pack: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: Callable, words: str
) -> None:
    hostile = tmp_path / "hostile.h5"
    shutil.copy(pack, hostile)
    with h5py.File(hostile, "r+") as h5:
        damage(h5)
    code, _, err = run(capsys, "train", str(hostile), "--out", str(tmp_path / "w"), *FAST)
    line = one_error_line(err)
    assert code == 5 and str(hostile) in line and re.search(words, line), line
    assert not (tmp_path / "w").exists()


def test_frames_smaller_than_the_network_input_are_refused(
    pack: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    small = tmp_path / "small.h5"
    shutil.copy(pack, small)
    with h5py.File(small, "r+") as h5:
        for trial in h5["trials"].values():
            for key in [k for k in trial if k.startswith("reference_")]:
                _replace(trial, key, data=np.zeros((10, 10, 3), np.uint8))
            for sub in (g for k, g in trial.items() if k.startswith("sub_")):
                for key in [k for k in sub if k.startswith("images_")]:
                    frames = sub[key].shape[0]
                    _replace(sub, key, data=np.full((frames, 10, 10, 3), 128, np.uint8), compression="gzip")
    code, _, err = run(capsys, "train", str(small), "--out", str(tmp_path / "w"), *FAST)
    line = one_error_line(err)
    assert code == 5 and "frames are 10x10 px, smaller than the network's 48x48 input" in line
    assert not (tmp_path / "w").exists()
