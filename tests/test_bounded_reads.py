"""Every TOML and JSON file the tools read, and every dataset image, goes through one bounded reader
(`gripkit.files.safe_read`): a FIFO or a device is refused without blocking, a file past its kind's size cap is not
read, a nest deeper than MAX_DEPTH (50,000 brackets used to be RecursionError, exit 70) and a frames.json of
100,000 records are refused in one line naming the file, and in `validate` each bad file is a finding of its
own while the report goes on.

Each command that could block on a FIFO runs in a subprocess with a timeout: a hang fails the test instead
of hanging the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gripkit.collect.letac.reader import scan_letac
from gripkit.dataset import open_dataset
from gripkit.dataset.fsio import MAX_FRAME_RECORDS
from gripkit.dataset.protocol import load_materials, load_protocol
from gripkit.dataset.validate import check_dataset
from gripkit.drivers.robotiq.calibration import CalibrationStore
from gripkit.errors import ConfigError, DataError, GripkitError
from gripkit.files.safe_read import MAX_DEPTH, MIB, FileKind, load_json, load_toml, read_bytes
from gripkit.rig.config import load_rig_file
from gripkit.sim.catalog import load_catalog
from tests.test_collect_sim import assert_one_line_error, gripkit
from tests.test_letac_import import tree  # noqa: F401 - fixture

DEEP_JSON = "[" * 50_000 + "]" * 50_000
DEEP_TOML = "x = " + "[" * 50_000 + "]" * 50_000 + "\n"
KIND = FileKind("a test file", MIB, DataError, "frames", 10)


def nested(depth: int) -> str:
    return "[" * depth + "]" * depth


def assert_refused_in_one_line(exc: GripkitError, path: Path, *words: str) -> None:
    message = str(exc)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    for word in words:
        assert word in message, message


# ---- the reader ---------------------------------------------------------------------------------------------
def test_a_fifo_is_refused_before_it_is_opened(tmp_path: Path) -> None:
    fifo = tmp_path / "protocol.toml"
    os.mkfifo(fifo)
    code = ("import sys\nfrom gripkit.dataset.protocol import load_protocol\nfrom gripkit.errors import ConfigError\n"
            "try:\n    load_protocol(sys.argv[1])\nexcept ConfigError as exc:\n    print(exc)\n")
    result = subprocess.run([sys.executable, "-c", code, str(fifo)], capture_output=True, text=True, timeout=60)
    assert result.stdout == f"{fifo}: a FIFO, not a regular file; not read as a protocol file\n", result.stderr


@pytest.mark.parametrize(("path", "what"), [("/dev/zero", "a character device"), ("/", "a folder")])
def test_a_device_or_a_folder_is_refused(path: str, what: str) -> None:
    with pytest.raises(DataError) as raised:
        read_bytes(Path(path), KIND)
    assert_refused_in_one_line(raised.value, Path(path), f"{what}, not a regular file; not read as a test file")


def test_a_file_past_its_cap_is_not_read(tmp_path: Path) -> None:
    big = tmp_path / "slippage.toml"
    big.write_text("# padding\n" * (MIB // 10 + 1))
    with pytest.raises(ConfigError) as raised:
        load_protocol(big)
    assert_refused_in_one_line(raised.value, big, f"{big.stat().st_size} bytes, more than the 1 MiB a protocol file "
                                                  "may hold; not read")


def test_nesting_is_capped_exactly_at_max_depth(tmp_path: Path) -> None:
    path = tmp_path / "f.json"
    assert load_json(nested(MAX_DEPTH), path, KIND) == load_json(nested(MAX_DEPTH), path, KIND)
    for text in (nested(MAX_DEPTH + 1), DEEP_JSON, '{"a": ' * (MAX_DEPTH + 1) + "1" + "}" * (MAX_DEPTH + 1)):
        with pytest.raises(DataError) as raised:
            load_json(text, path, KIND)
        assert_refused_in_one_line(raised.value, path, f"nested more than {MAX_DEPTH} levels deep")
    assert load_toml("x = " + nested(MAX_DEPTH - 1), path, KIND)  # the table itself is one level
    for text in ("x = " + nested(MAX_DEPTH), DEEP_TOML, "[" + ".".join(["a"] * 40) + "]\n"):
        with pytest.raises(DataError, match="nested more than"):
            load_toml(text, path, KIND)


def test_records_are_capped_before_anything_reads_them(tmp_path: Path) -> None:
    path = tmp_path / "frames.json"
    assert load_json(json.dumps({"frames": [{}] * 10}), path, KIND)
    with pytest.raises(DataError) as raised:
        load_json(json.dumps({"frames": [{}] * 11}), path, KIND)
    assert_refused_in_one_line(raised.value, path, "11 records in 'frames', more than the 10 a test file may hold")


# ---- every settings file --------------------------------------------------------------------------------------
def _calibration(path: Path) -> object:
    return CalibrationStore(path).load("G1")


SETTINGS = {
    "protocol": (load_protocol, ".toml", DEEP_TOML, "a protocol file"),
    "materials": (load_materials, ".toml", DEEP_TOML, "a materials file"),
    "rig file": (load_rig_file, ".toml", DEEP_TOML, "a rig file"),
    "catalog": (load_catalog, ".toml", DEEP_TOML, "an object catalog"),
    "calibration": (_calibration, ".json", DEEP_JSON, "a calibration file"),
}


@pytest.mark.parametrize("which", sorted(SETTINGS))
@pytest.mark.parametrize("hostile", ["deep", "fifo", "/dev/zero"])
def test_every_settings_file_refuses_hostile_files_in_one_line(tmp_path: Path, which: str, hostile: str) -> None:
    load, suffix, deep, what = SETTINGS[which]
    path = tmp_path / f"file{suffix}"
    if hostile == "deep":
        path.write_text(deep)
    elif hostile == "fifo":
        os.mkfifo(path)
    else:
        path = Path("/dev/zero")
    with pytest.raises(ConfigError) as raised:
        load(path)
    words = {"deep": f"nested more than {MAX_DEPTH} levels deep, deeper than {what} may nest",
             "fifo": f"a FIFO, not a regular file; not read as {what}",
             "/dev/zero": f"a character device, not a regular file; not read as {what}"}[hostile]
    assert_refused_in_one_line(raised.value, path, words)


def test_letac_labels_nested_deep_are_refused(tree: Path) -> None:  # noqa: F811
    (tree / "labels.json").write_text(DEEP_JSON)
    with pytest.raises(DataError) as raised:
        scan_letac(tree)
    assert_refused_in_one_line(raised.value, tree / "labels.json", "deeper than a LeTac labels file may nest")


def test_the_collect_command_refuses_a_fifo_or_dev_zero_as_its_protocol(tmp_path: Path) -> None:
    fifo = tmp_path / "p.toml"
    os.mkfifo(fifo)
    for protocol, words in ((fifo, "a FIFO"), ("/dev/zero", "a character device")):
        result = gripkit("collect", "--sim", "-m", "wood", "--protocol", str(protocol), "--out", str(tmp_path / "d"),
                         timeout=60)
        assert result.returncode == 2
        assert_one_line_error(result, str(protocol), words, "not read as a protocol file")
    assert not (tmp_path / "d").exists()


# ---- the dataset's files --------------------------------------------------------------------------------------
@pytest.fixture
def dataset(wood_trial_copy: Path) -> Path:
    return wood_trial_copy


def subs(root: Path) -> list[Path]:
    return sorted((root / "trial_001").glob("sub_*_slip_*"))


def test_each_hostile_json_file_is_its_own_finding_and_the_report_goes_on(dataset: Path) -> None:
    """A 50,000-deep frames.json, frames.json of 100,000 small records (past the count cap) and of 100,000 real
    ones (47 MB: past the size cap) and a deleted frame, in four sub-trials: four problems, each naming its file
    (the deep one used to end the whole report in exit 70, the long ones took minutes)."""
    first, second, third, fourth = subs(dataset)
    (first / "frames.json").write_text(DEEP_JSON)
    meta = json.loads((second / "frames.json").read_text())
    (second / "frames.json").write_text(json.dumps({**meta, "frames": [{}] * 100_000}))
    (fourth / "frames.json").write_text(json.dumps({**meta, "frames": [meta["frames"][0]] * 100_000}))
    size = (fourth / "frames.json").stat().st_size
    gone = sorted(third.glob("1_*.png"))[3]
    gone.unlink()
    report = check_dataset(dataset)
    found = {p.path: p.what for p in report.problems}
    assert found == {
        f"{first.relative_to(dataset)}/frames.json": f"nested more than {MAX_DEPTH} levels deep, deeper than a "
                                                     "sub-trial description may nest; not read",
        f"{second.relative_to(dataset)}/frames.json": f"100000 records in 'frames', more than the {MAX_FRAME_RECORDS} "
                                                      "a sub-trial description may hold; not read",
        f"{fourth.relative_to(dataset)}/frames.json": f"{size} bytes, more than the 8 MiB a sub-trial description "
                                                      "may hold; not read",
        f"{gone.relative_to(dataset)}": found.get(f"{gone.relative_to(dataset)}", "missing"),
    }, found
    assert found[str(gone.relative_to(dataset))].startswith("missing")
    with pytest.raises(DataError, match="nested more than"):  # what training and replay read through
        [sub for trial in open_dataset(dataset).trials() for sub in trial.sub_trials()]


@pytest.mark.parametrize("name", ["dataset.json", "trial_001/trial.json"])
def test_a_deep_dataset_or_trial_description_is_one_line(dataset: Path, name: str) -> None:
    (dataset / name).write_text(DEEP_JSON)
    validated = gripkit("dataset", "validate", str(dataset))
    assert validated.returncode == 1 and f"{dataset / name}: nested more than {MAX_DEPTH} levels" in validated.stdout
    for args in (("dataset", "info", str(dataset)), ("replay", "1", "--dataset", str(dataset))):
        result = gripkit(*args)
        assert result.returncode == 5
        assert_one_line_error(result, f"{dataset / name}: nested more than {MAX_DEPTH} levels")


def test_a_fifo_in_place_of_a_frame_hangs_no_command(dataset: Path, tmp_path: Path) -> None:
    frame = sorted(subs(dataset)[2].glob("2_*.png"))[4]
    frame.unlink()
    os.mkfifo(frame)
    validated = gripkit("dataset", "validate", str(dataset), timeout=120)
    assert validated.returncode == 1 and f"{frame}: not a regular file" in validated.stdout
    for args in (("dataset", "pack", str(dataset), "--out", str(tmp_path / "p.h5")),
                 ("dataset", "export", str(dataset), "--format", "robomimic", "--out", str(tmp_path / "r.hdf5"))):
        result = gripkit(*args, timeout=120)
        assert result.returncode == 5
        assert_one_line_error(result, str(frame.relative_to(dataset)), "not a regular file")
    replayed = gripkit("replay", "1", "--dataset", str(dataset), timeout=120)
    assert "Traceback" not in replayed.stderr
    assert f"{frame}: a FIFO, not a regular file; not read as a dataset image" in replayed.stderr
    pytest.importorskip("torch")
    trained = gripkit("train", str(dataset), "--out", str(tmp_path / "w"), "--epochs", "1", timeout=300)
    assert trained.returncode == 5
    assert_one_line_error(trained, str(frame), "a FIFO, not a regular file")
    assert not (tmp_path / "w").exists()


def test_a_list_where_frames_json_names_its_slip_source_is_a_finding(dataset: Path) -> None:
    """Found by fuzzing trial.json and frames.json: an unhashable value here was a TypeError (exit 70)."""
    path = subs(dataset)[0] / "frames.json"
    meta = json.loads(path.read_text())
    meta["slip_opening_source"] = ["world"]
    path.write_text(json.dumps(meta))
    found = [p for p in check_dataset(dataset).problems if p.path == str(path.relative_to(dataset))]
    assert any("slip_opening_source must be one of" in p.what for p in found), found
