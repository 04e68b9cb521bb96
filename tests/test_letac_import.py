"""`gripkit dataset import-letac` on real JPEG trees in the LeTac-MPC layout (built here with cv2, labels as the
authors' pickled `.npy` dicts made with numpy, or labels.json), and on the shared sample when it is present."""

from __future__ import annotations

import fcntl
import json
import os
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.cli import main
from gripkit.collect.letac.importer import import_letac
from gripkit.dataset import open_dataset
from gripkit.dataset.pack import pack_dataset, read_packed
from gripkit.dataset.validate import check_dataset
from gripkit.errors import UsageError
from gripkit.figures.trial import plot_trial
from gripkit.files.swap import replaced_path
from gripkit.replay import predict_over_trial, replay_summary

GEL = "tr_{t}_dp_{k}_gel_x_0.22041096300963026_y_-9.2218_gp_{gp}"
EMPTY = "tr_1_dp_1_empty_x_0_y_0_gp_30"


def jpeg(rng: np.random.Generator, size: tuple[int, int] = (224, 224), noise: float = 6.0) -> bytes:
    """A GelSight-like frame (markers on a tinted gel, noise) as real JPEG bytes."""
    height, width = size
    image = np.full((height, width, 3), (150, 120, 90), np.float64)
    for y in range(12, height, 28):
        for x in range(12, width, 28):
            cv2.circle(image, (x, y), 4, (30, 30, 30), -1)
    image += rng.normal(0, noise, image.shape)
    ok, data = cv2.imencode(".jpg", np.clip(image, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return data.tobytes()


def write_folder(root: Path, material: str, name: str, openings: list[float], rng: np.random.Generator, **kw) -> Path:
    folder = root / material / name
    folder.mkdir(parents=True)
    for number, opening in enumerate(openings, start=1):
        (folder / f"gp_{opening}_frame{number:06d}.jpg").write_bytes(jpeg(rng, **kw))
    return folder


def save_npy_dict(path: Path, labels: dict) -> None:
    np.save(path, labels, allow_pickle=True)  # how the authors saved theirs: a pickled dict in an object array


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """gel: trial 1 (two folders), trial 2 (one), trial 3 (no label); empty: trial 1; labels in gel.npy."""
    rng = np.random.default_rng(0)
    src = tmp_path / "letac"
    write_folder(src, "gel", GEL.format(t=1, k=1, gp=8.7), [8.7, 8.7, 9.15], rng)
    write_folder(src, "gel", GEL.format(t=1, k=2, gp=9.3), [9.3, 9.62, 9.85], rng)
    write_folder(src, "gel", GEL.format(t=2, k=1, gp=8.7), [8.7, 9.0], rng)
    write_folder(src, "gel", GEL.format(t=3, k=1, gp=8.7), [8.7, 9.0], rng)
    write_folder(src, "empty", EMPTY, [30, 30, 30], rng)
    save_npy_dict(src / "gel.npy", {1: np.float32(9.451), 2: 10.0})
    return src


def run_cli(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ---- a synthetic tree ---------------------------------------------------------------------------------------


def test_a_tree_becomes_a_one_sensor_dataset_that_validates(tree: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    summary = import_letac(tree, out)
    assert (summary.trials, summary.sub_trials, summary.frames) == (3, 4, 11)
    assert (summary.labelled_trials, summary.empty_trials, summary.skipped_unlabelled) == (2, 1, ("gel tr_3",))
    assert (summary.frame_size, summary.labels_from) == ((224, 224), "gel.npy")
    report = check_dataset(out)
    assert report.problems == [] and report.notes == []
    assert (report.trials, report.sub_trials, report.pairs, report.images) == (3, 4, 11, 14)  # + 3 references
    assert leftovers(tmp_path) == []

    meta = json.loads((out / "dataset.json").read_text())
    assert (meta["version"], meta["source"], meta["protocol"]) == (3, "letac-mpc import", None)
    assert meta["import"]["skipped_unlabelled_trials"] == ["gel tr_3"]
    assert meta["import"]["reference_frames"].startswith("derived: the per-pixel median of the empty trials' frames")
    assert meta["rig"]["agents"][0]["sensor"]["frame_size"] == [224, 224]

    dataset = open_dataset(out)
    assert dataset.agents == 1 and dataset.source == "letac-mpc import"
    empty, gel_1, gel_2 = dataset.trials()  # materials in name order, then trial numbers
    assert (empty.material, gel_1.material, gel_2.material) == ("empty", "gel", "gel")
    assert gel_1.meta["source"]["trial"] == 1 and gel_2.meta["source"]["trial"] == 2
    assert gel_1.meta["source"]["label_mm"] == pytest.approx(9.451, abs=1e-6)  # the exact float32 label kept
    assert [f["name"] for f in gel_1.meta["source"]["folders"]] == [GEL.format(t=1, k=k, gp=gp)
                                                                     for k, gp in ((1, 8.7), (2, 9.3))]
    assert gel_1.meta["source"]["folders"][0]["x"] == 0.22041096300963026
    assert gel_1.meta["source"]["folders"][0]["y"] == -9.2218
    assert (gel_1.meta["started"], gel_1.meta["reference_images"], gel_1.meta["slip_opening_mm"]) == (
        None, ["reference_1.png"], 9.45)

    first, second = gel_1.sub_trials()
    assert [s.folder for s in (first, second)] == ["sub_1_slip_9.45mm", "sub_2_slip_9.45mm"]
    assert first.labels_mm == (9.45,) and first.targets_mm.tolist() == [[9.45]] * 3
    record = second.frames[1]
    assert (record.measured_opening_mm, record.commanded_opening_mm, record.velocity_mm_s) == ((9.62,), (9.62,),
                                                                                              (0.0,))
    assert np.isnan(record.sensor_timestamps_s[0]) and record.sensor_counters == (None,) and record.object == (None,)
    assert [r.slip for r in second.frames] == [(False,), (True,), (True,)]  # opening >= 9.45 - 0.05 mm
    raw = json.loads((second.path / "frames.json").read_text())["frames"][1]
    assert raw["sensor_timestamps_s"] == [None] and raw["source_file"].startswith("gel/tr_1_dp_2_gel_x_")

    (target,) = [s.targets_mm for s in empty.sub_trials()]
    assert empty.sub_trials()[0].labels_mm is None and target.tolist() == [[28.5]] * 3  # 30 mm - 1.5 mm

    images = first.load_images(2)
    assert isinstance(images, tuple) and len(images) == 1 and images[0].shape == (224, 224, 3)
    jpg = sorted((tree / "gel" / GEL.format(t=1, k=1, gp=8.7)).iterdir())[2]
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(jpg.read_bytes(), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(images[0], decoded)  # the very pixels of the JPEG, losslessly


def decode(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_each_trial_gets_a_reference_from_the_empty_trials_never_its_own_frames(tree: Path, tmp_path: Path) -> None:
    """LeTac-MPC recorded no no-contact reference: the empty trials are the same sensor with nothing held."""
    rng = np.random.default_rng(5)
    write_folder(tree, "empty", EMPTY.replace("tr_1", "tr_2"), [30, 30], rng, noise=20.0)
    dataset = open_dataset(import_letac(tree, tmp_path / "ds").out)
    first = [decode(p) for p in sorted((tree / "empty" / EMPTY).iterdir())]
    second = [decode(p) for p in sorted((tree / "empty" / EMPTY.replace("tr_1", "tr_2")).iterdir())]
    median = np.median(np.stack(first + second), axis=0).round().astype(np.uint8)
    empty_1, empty_2, gel_1, gel_2 = dataset.trials()
    for trial in (gel_1, gel_2):
        assert trial.meta["reference_images"] == ["reference_1.png"]
        assert np.array_equal(trial.load_reference(1), median)
    # an empty trial's reference is the other empty trials' frames: at run time a reference is taken before
    assert np.array_equal(empty_1.load_reference(1), np.median(np.stack(second), axis=0).round().astype(np.uint8))
    assert np.array_equal(empty_2.load_reference(1), np.median(np.stack(first), axis=0).round().astype(np.uint8))
    assert check_dataset(tmp_path / "ds").problems == []


def test_a_source_without_empty_trials_gets_no_references(tree: Path, tmp_path: Path) -> None:
    import shutil

    shutil.rmtree(tree / "empty")
    out = import_letac(tree, tmp_path / "ds").out
    assert json.loads((out / "dataset.json").read_text())["import"]["reference_frames"] is None
    assert all(t.meta["reference_images"] == [] for t in open_dataset(out).trials())


def jpeg_declaring(width: int, height: int) -> bytes:
    """A real small JPEG whose frame header (SOF0) is edited to declare another size."""
    data = bytearray(jpeg(np.random.default_rng(0), size=(16, 16)))
    at = data.index(b"\xff\xc0")
    data[at + 5 : at + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


def test_a_jpeg_bomb_is_refused_from_its_header(tree: Path, tmp_path: Path, capsys) -> None:
    """A 30000×30000 frame declared in a few hundred bytes: refused before libjpeg allocates 2.6 GB."""
    bomb = sorted((tree / "gel" / GEL.format(t=2, k=1, gp=8.7)).iterdir())[1]
    bomb.write_bytes(jpeg_declaring(30000, 30000))
    assert refused(capsys, tree, tmp_path / "ds") == (
        f"{bomb}: JPEG declares 30000x30000 pixels, not a tactile frame's (at most 1280x960; not decoded)")
    assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (b"GIF89a", "not a JPEG file"),
        (b"\xff\xd8\xff\xe0\x00\x10JFIF", "truncated JPEG"),
        (b"\xff\xd8\xff\xda\x00\x08" + bytes(8), "image data before its frame header"),
        (b"\xff\xd8\x00\x00\x00\x00", "no marker where one belongs"),
    ],
)
def test_jpeg_headers_that_say_nothing_usable(data: bytes, words: str) -> None:
    from gripkit.collect.letac.jpeg_check import jpeg_problem

    assert words in jpeg_problem(data)
    assert jpeg_problem(jpeg_declaring(224, 224)) is None
    assert "declares 0x224" in jpeg_problem(jpeg_declaring(0, 224))


def test_the_import_packs_and_replays(tree: Path, tmp_path: Path) -> None:
    out = import_letac(tree, tmp_path / "ds").out
    packed = read_packed(pack_dataset(out, tmp_path / "ds.h5"))
    assert packed["attrs"]["agents"] == 1
    index = packed["index"]
    assert index["target_mm"].shape == (11, 1) and index["labels_mm"].shape == (11, 1)
    assert index["target_mm"][:3, 0].tolist() == [28.5] * 3 and np.isnan(index["labels_mm"][:3]).all()
    sub = packed["trials"]["trial_002"]["sub_1"]
    assert sub["images_1"].shape == (3, 224, 224, 3) and "images_2" not in sub
    assert sub["sensor_counters"].tolist() == [[-1]] * 3 and np.isnan(sub["sensor_timestamps_s"]).all()
    trial = open_dataset(out).trial(2)
    summary = replay_summary(trial)
    assert [(s.label_mm, s.slip_frames, s.dropped_frames) for s in summary] == [((9.45,), (0,), (None,)),
                                                                                ((9.45,), (2,), (None,))]
    assert summary[0].frame_spacing_median_s is None and summary[1].opening_range_mm == ((9.3, 9.85),)
    plot = plot_trial(trial, tmp_path / "t2.png")
    assert cv2.imread(str(plot)) is not None


def test_a_single_agent_controller_runs_over_the_import_and_a_two_agent_one_is_refused(
    tree: Path, tmp_path: Path, capsys
) -> None:
    out = import_letac(tree, tmp_path / "ds").out
    for kind in ("single", "two-agent"):
        code, _, err = run_cli(capsys, "weights", "init", "--kind", kind, "--out", tmp_path / f"{kind}.npz")
        assert code == 0, err
    trial = open_dataset(out).trial(2)
    predictions = predict_over_trial(trial, tmp_path / "single.npz")
    assert predictions.plan_mm.shape[:2] == (6, 1) and predictions.agent_order == (1,)
    assert predictions.label_mm.tolist() == [[9.45]] * 6 and np.isfinite(predictions.error_mm).all()
    with pytest.raises(UsageError, match="is a two-agent controller and .* records one sensor"):
        predict_over_trial(trial, tmp_path / "two-agent.npz")


def test_labels_json_is_read_when_present(tree: Path, tmp_path: Path) -> None:
    (tree / "labels.json").write_text(json.dumps({"gel": {"1": 9.6, "2": None, "3": 9.9}, "empty": {"1": None}}))
    summary = import_letac(tree, tmp_path / "ds")
    assert (summary.labels_from, summary.skipped_unlabelled) == ("labels.json", ("gel tr_2",))
    assert [t.meta["slip_opening_mm"] for t in open_dataset(tmp_path / "ds").trials()] == [None, 9.6, 9.9]


def test_a_material_without_labels_imports_only_its_empty_trials(tree: Path, tmp_path: Path) -> None:
    (tree / "gel.npy").unlink()
    summary = import_letac(tree, tmp_path / "ds")
    assert (summary.trials, summary.labelled_trials, summary.labels_from) == (1, 0, "none")
    assert summary.skipped_unlabelled == ("gel tr_1", "gel tr_2", "gel tr_3")
    assert check_dataset(tmp_path / "ds").problems == []


def test_the_cli_prints_one_summary_line_and_json(tree: Path, tmp_path: Path, capsys) -> None:
    code, out, err = run_cli(capsys, "dataset", "import-letac", tree, "--out", tmp_path / "ds")
    assert (code, err) == (0, "")
    assert out.startswith(f"imported 3 trials (4 sub-trials, 11 frames, 224x224) from {tree} into {tmp_path / 'ds'}")
    assert out.rstrip().endswith("2 labelled, 1 empty (targets: opening -1.5 mm); 1 unlabelled trial(s) skipped; "
                                 "labels from gel.npy")
    code, out, _ = run_cli(capsys, "dataset", "import-letac", tree, "--out", tmp_path / "ds", "--force", "--json")
    assert code == 0 and json.loads(out)["skipped_unlabelled"] == ["gel tr_3"]
    code, out, _ = run_cli(capsys, "dataset", "validate", tmp_path / "ds")
    assert (code, out) == (0, "ok: 3 trials, 4 sub-trials, 11 pairs, 14 images checked\n")
    code, out, _ = run_cli(capsys, "dataset", "info", tmp_path / "ds")
    assert code == 0 and "source    letac-mpc import (no protocol, timestamps, counters or reference frames)" in out
    code, out, _ = run_cli(capsys, "replay", "2", "--dataset", tmp_path / "ds")
    assert code == 0 and "sub_1" not in out and "9.45" in out
    code, _, err = run_cli(capsys, "replay", "2", "--dataset", tmp_path / "ds", "--on-rig", "--sim", "--out",
                           tmp_path / "r")
    assert code == 2 and err.startswith(f"gripkit: error: {tmp_path / 'ds'} was imported (letac-mpc import): it has "
                                        "no recorded commands or protocol to replay on a rig")
    assert not (tmp_path / "r").exists()


# ---- bad input: one line, non-zero exit, nothing at --out ---------------------------------------------------


def refused(capsys, tree: Path, out: Path, *extra: object) -> str:
    code, stdout, err = run_cli(capsys, "dataset", "import-letac", tree, "--out", out, *extra)
    assert code == 5 and stdout == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("gripkit: error: ")
    return err.removeprefix("gripkit: error: ").rstrip("\n")


def test_a_missing_source_or_one_not_in_the_layout(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ds"
    assert refused(capsys, tmp_path / "none", out) == f"{tmp_path / 'none'}: no such folder (expected the LeTac-MPC " \
        "dataset folder)"
    (tmp_path / "src" / "gel" / "photos").mkdir(parents=True)
    assert refused(capsys, tmp_path / "src", out) == f"{tmp_path / 'src'}: not the LeTac-MPC layout (no <material>/" \
        "tr_<t>_dp_<k>_<name>_x_<x>_y_<y>_gp_<mm>/gp_<mm>_frame<N>.jpg folders)"
    assert not out.exists() and leftovers(tmp_path) == []


def test_a_stray_folder_or_frame_is_named(tree: Path, tmp_path: Path, capsys) -> None:
    (tree / "gel" / "tr_9_extra").mkdir()
    assert refused(capsys, tree, tmp_path / "ds") == f"{tree / 'gel' / 'tr_9_extra'}: not a LeTac-MPC trial folder " \
        "(expected tr_<t>_dp_<k>_<name>_x_<x>_y_<y>_gp_<mm>)"
    (tree / "gel" / "tr_9_extra").rmdir()
    stray = tree / "empty" / EMPTY / "frame_a.jpg"
    stray.write_bytes(b"")
    assert refused(capsys, tree, tmp_path / "ds") == f"{stray}: not a LeTac-MPC frame (expected gp_<opening mm>_" \
        "frame<N>.jpg)"
    assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


def test_an_unreadable_jpeg_leaves_nothing(tree: Path, tmp_path: Path, capsys) -> None:
    broken = sorted((tree / "gel" / GEL.format(t=2, k=1, gp=8.7)).iterdir())[1]
    broken.write_bytes(broken.read_bytes()[:40])  # a JPEG header, no image
    assert refused(capsys, tree, tmp_path / "ds") == f"{broken}: truncated JPEG (a header segment is cut short)"
    assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


def test_a_frame_of_another_size_is_refused_not_resampled(tree: Path, tmp_path: Path, capsys) -> None:
    folder = tree / "gel" / GEL.format(t=2, k=1, gp=8.7)
    (folder / "gp_9.1_frame000003.jpg").write_bytes(jpeg(np.random.default_rng(1), size=(240, 320)))
    assert refused(capsys, tree, tmp_path / "ds") == f"{folder}: a frame is 320x240, the others 224x224: a " \
        "dataset's images have one size, and nothing is resampled"
    assert not (tmp_path / "ds").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"gel": ', "labels.json: broken JSON (Expecting value at line 1 column 9)"),
        ("[1, 2]", "labels.json: must map each material to {trial: opening mm}, got list"),
        ('{"gel": 9.5}', "labels.json: gel must map trial numbers to openings, got float"),
        ('{"gel": {"one": 9.5}}', "labels.json: gel: key 'one' is not a trial number"),
        ('{"gel": {"1": "9.5"}}', "labels.json: gel.1: '9.5' is not an opening in mm (a positive number or null)"),
        ('{"gel": {"1": -2}}', "labels.json: gel.1: -2 is not an opening in mm (a positive number or null)"),
    ],
)
def test_a_malformed_labels_json(tree: Path, tmp_path: Path, capsys, text: str, message: str) -> None:
    (tree / "labels.json").write_text(text)
    assert refused(capsys, tree, tmp_path / "ds") == f"{tree}/{message}"
    assert not (tmp_path / "ds").exists()


def test_a_malicious_pickle_is_refused_without_running(tree: Path, tmp_path: Path, capsys) -> None:
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self) -> tuple:
            return os.system, (f"touch {marker}",)

    payload = pickle.dumps({1: Exploit()}, protocol=3)
    header = np.lib.format.header_data_from_array_1_0(np.array(None, dtype=object))
    with open(tree / "gel.npy", "wb") as handle:  # a well-formed .npy whose pickle calls os.system on load
        np.lib.format.write_array_header_1_0(handle, header)
        handle.write(payload)
    assert refused(capsys, tree, tmp_path / "ds") == f"{tree / 'gel.npy'}: pickle refused: it would call " \
        f"{os.system.__module__}.system (only a dict of trial numbers to openings is read)"
    assert not marker.exists() and not (tmp_path / "ds").exists()
    pickle.loads(payload)  # the payload is live: an ordinary unpickler runs it (here: a harmless touch)
    assert marker.exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (np.array([9.5, 10.0]), "holds a float64 array of shape (2,), not a dict of trial labels"),
        (np.array([{1: 9.5}], dtype=object), "holds a object array of shape (1,), not a dict of trial labels"),
        ({"x": 9.5}, "key 'x' is not a trial number"),
        ({1: "9.5"}, "trial 1: str '9.5' is not an opening in mm"),
        ({1: np.float32("nan")}, "trial 1: nan is not an opening in mm"),
    ],
)
def test_a_label_file_that_is_not_a_dict_of_openings(tree: Path, tmp_path: Path, capsys, content, message) -> None:
    if isinstance(content, np.ndarray):
        np.save(tree / "gel.npy", content, allow_pickle=True)
    else:
        save_npy_dict(tree / "gel.npy", content)
    assert refused(capsys, tree, tmp_path / "ds") == f"{tree / 'gel.npy'}: {message}"


def test_a_truncated_or_foreign_npy(tree: Path, tmp_path: Path, capsys) -> None:
    data = (tree / "gel.npy").read_bytes()
    (tree / "gel.npy").write_bytes(data[:-20])
    assert refused(capsys, tree, tmp_path / "ds").startswith(f"{tree / 'gel.npy'}: not a readable pickle (")
    (tree / "gel.npy").write_text("labels: 9.5")
    assert refused(capsys, tree, tmp_path / "ds").startswith(f"{tree / 'gel.npy'}: not a .npy file (")


def test_an_existing_out_is_refused_unless_forced_and_only_a_dataset_is_replaced(
    tree: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert refused(capsys, tree, out) == f"{out}: already exists; choose another output folder (--out), or " \
        "replace it (--force)"
    assert refused(capsys, tree, out, "--force") == f"{out}: exists and is not a gripkit dataset; not replaced, " \
        "even when replacing (--force)"
    assert (out / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    assert refused(capsys, tree, tmp_path / "file", "--force") == f"{tmp_path / 'file'}: exists and is not a " \
        "folder; not replaced, even when replacing (--force)"
    other = tmp_path / "other"
    import_letac(tree, other)
    (tree / "labels.json").write_text(json.dumps({"gel": {"1": 9.6, "2": 9.7, "3": 9.8}}))
    assert refused(capsys, tree, other) == f"{other}: already exists; choose another output folder (--out), or " \
        "replace it (--force)"
    assert open_dataset(other).trial(2).meta["slip_opening_mm"] == 9.45  # untouched
    code, _, err = run_cli(capsys, "dataset", "import-letac", tree, "--out", other, "--force")
    assert code == 0, err
    assert open_dataset(other).trial(2).meta["slip_opening_mm"] == 9.6 and len(open_dataset(other).trials()) == 4
    assert leftovers(tmp_path) == []


def test_a_forced_import_killed_between_its_renames_gets_the_old_dataset_back(
    tree: Path, tmp_path: Path, capsys
) -> None:
    """kill -9 after the old dataset was moved aside and before the new one took its name: the next import puts
    the old one back first, so without --force it is refused and the dataset is whole."""
    out = tmp_path / "ds"
    import_letac(tree, out)
    trials = len(open_dataset(out).trials())
    os.replace(out, replaced_path(out))
    assert refused(capsys, tree, out) == f"{out}: already exists; choose another output folder (--out), or " \
        "replace it (--force)"
    assert len(open_dataset(out).trials()) == trials and leftovers(tmp_path) == []


def test_a_second_import_into_the_same_out_is_refused_while_one_runs(tree: Path, tmp_path: Path, capsys) -> None:
    """Another run's claim on --out (its flocked `.ds.lock`, taken here on a descriptor of our own as that run's
    would be): the import is refused in one line and writes nothing."""
    out = tmp_path / "ds"
    fd = os.open(out.with_name(".ds.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        code, _, err = run_cli(capsys, "dataset", "import-letac", tree, "--out", out)
    finally:
        os.close(fd)
    assert code != 0 and len(err.strip().splitlines()) == 1 and str(out) in err, err
    assert not out.exists()


def test_an_out_inside_the_source_or_in_a_missing_folder(tree: Path, tmp_path: Path, capsys) -> None:
    assert refused(capsys, tree, tree / "ds") == f"{tree / 'ds'}: the output folder (--out) must lie outside " \
        f"the source {tree} (and not contain it)"
    assert refused(capsys, tree, tmp_path / "no" / "ds") == f"{tmp_path / 'no' / 'ds'}: folder {tmp_path / 'no'} " \
        "does not exist"


def test_a_full_disk_leaves_nothing_at_out(tree: Path, tiny_disk: Path, capsys) -> None:
    rng = np.random.default_rng(2)
    for k in (3, 4, 5):  # noisy frames: about 150 kB each as PNG, 2 MB hold fewer than all of them
        write_folder(tree, "gel", GEL.format(t=1, k=k, gp=10), [10.0] * 10, rng, noise=40.0)
    out = tiny_disk / "ds"
    message = refused(capsys, tree, out)
    assert message.startswith(f"cannot write {out}: No space left on device (writing trial_00")
    assert message.endswith(f"); nothing was left at {out}")
    assert list(tiny_disk.iterdir()) == []


# ---- the shared sample --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sample_import(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, object]:
    from tests.conftest import LETAC_SAMPLE

    if not LETAC_SAMPLE.is_dir():
        pytest.skip("../shared/data/letac-sample is not present")
    out = tmp_path_factory.mktemp("letac") / "ds"
    return LETAC_SAMPLE, out, import_letac(LETAC_SAMPLE, out)


def test_the_whole_sample_imports_with_its_counts_and_pixels(letac_sample: Path, sample_import) -> None:
    _, out, summary = sample_import
    assert (summary.trials, summary.sub_trials, summary.frames) == (24, 51, 510)
    assert (summary.labelled_trials, summary.empty_trials, summary.skipped_unlabelled) == (21, 3, ())
    assert (summary.frame_size, summary.labels_from) == ((224, 224), "labels.json")
    report = check_dataset(out)
    assert report.problems == [] and (report.sub_trials, report.pairs, report.images) == (51, 510, 534)
    dataset = open_dataset(out)
    labels = json.loads((letac_sample / "labels.json").read_text())
    for trial in dataset.trials():
        source = trial.meta["source"]
        assert source["label_mm"] == labels[trial.material][str(source["trial"])]
        frames = sum(len(s.frames) for s in trial.sub_trials())
        jpegs = sum(len(list((letac_sample / trial.material / f["name"]).glob("*.jpg"))) for f in source["folders"])
        assert frames == jpegs
    gel = next(t for t in dataset.trials() if t.material == "gel" and t.meta["source"]["trial"] == 2)
    sub = gel.sub_trials()[-1]
    assert sub.labels_mm == (18.08,) and sub.targets_mm.shape == (len(sub.frames), 1)
    raw = json.loads((sub.path / "frames.json").read_text())["frames"][4]
    jpg = letac_sample / raw["source_file"]
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(jpg.read_bytes(), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(sub.load_images(4)[0], decoded)
    assert float(jpg.name.split("_")[1]) == sub.frames[4].measured_opening_mm[0]


def test_the_sample_keeps_every_frame_past_its_label(letac_sample: Path, sample_import) -> None:
    """LeTac-MPC's data says "too open: close" in its frames past the label: none of them is dropped."""
    _, out, _ = sample_import
    labels = json.loads((letac_sample / "labels.json").read_text())
    imported = past = 0
    for trial in open_dataset(out).trials():
        if trial.material == "empty":
            continue
        label = labels[trial.material][str(trial.meta["source"]["trial"])]
        imported += sum(1 for s in trial.sub_trials() for r in s.frames if r.measured_opening_mm[0] > label)
        past += sum(1 for f in trial.meta["source"]["folders"]
                    for jpg in (letac_sample / trial.material / f["name"]).glob("*.jpg")
                    if float(jpg.name.split("_")[1]) > label)
    assert past > 100 and imported == past


def test_the_sample_packs_with_its_targets(sample_import, tmp_path: Path) -> None:
    _, out, _ = sample_import
    index = read_packed(pack_dataset(out, tmp_path / "letac.h5"))["index"]
    assert index["target_mm"].shape == (510, 1)
    empty = index["material"] == "empty"
    assert empty.sum() == 30 and index["target_mm"][empty, 0].tolist() == [28.5] * 30
    assert set(np.round(index["target_mm"][index["material"] == "hard_rubber", 0], 2)) == {8.2, 8.12, 8.58}
