"""`gripkit dataset export --format robomimic` and what every export shares (episodes, the split by trial, the
staging that leaves nothing half-written), on datasets written by the real writer, read back with h5py."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from gripkit.cli import main
from gripkit.dataset import DatasetWriter, open_dataset
from gripkit.dataset.split import split_by_trial
from gripkit.errors import DataError, UsageError
from gripkit.export.episodes import nominal_fps
from gripkit.export.robomimic import export_robomimic
from gripkit.export.staging import check_output_folder, staged
from tests.dataset_builder import RIG, begin, commit_sub_trial, small_protocol, write_sub_trial, write_trial
from tests.test_letac_import import tree  # noqa: F401 - the fixture: a small LeTac-MPC tree


def gripkit(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.fixture
def root(tmp_path: Path) -> Path:
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    for number, material in enumerate(("wood", "foam", "wood", "empty"), start=1):
        write_trial(writer, material, seed=number)
    trial = begin(writer, "foam", seed=9)  # stopped in its second sub-trial: one complete sub-trial exported
    commit_sub_trial(trial, write_sub_trial(trial, 1, np.random.default_rng(9)))
    write_sub_trial(trial, 2, np.random.default_rng(10), pairs=3).abort("gripper 2 fault 0x0E (overcurrent)")
    trial.finish("interrupted", "gripper 2 fault 0x0E (overcurrent)")
    writer.close()  # its lock held, the CLI would see a collection writing the dataset
    return tmp_path / "ds"


def _complete_sub_trials(root: Path) -> list:
    return [(t, s) for t in open_dataset(root).trials() for s in t.sub_trials() if s.status == "complete"]


def test_robomimic_holds_each_complete_sub_trial_as_a_demo(root: Path, tmp_path: Path) -> None:
    written = export_robomimic(root, tmp_path / "rm.hdf5", valid_fraction=0.2, seed=3)
    subs = _complete_sub_trials(root)
    assert (written.episodes, written.frames) == (17, 85) == (len(subs), 5 * len(subs))
    with h5py.File(tmp_path / "rm.hdf5", "r") as h5:
        data = h5["data"]
        assert data.attrs["total"] == 85 and sorted(data, key=lambda n: int(n[5:])) == [f"demo_{i}" for i in range(17)]
        env = json.loads(data.attrs["env_args"])
        assert env["env_name"] == "gripkit-slippage" and env["env_kwargs"]["agents"] == 2
        for number, (trial, sub) in enumerate(subs):
            demo = data[f"demo_{number}"]
            assert demo.attrs["num_samples"] == 5 and demo.attrs["trial"] == trial.name
            assert (demo.attrs["sub_trial"], demo.attrs["folder"]) == (sub.index, sub.folder)
            assert demo.attrs["active_agent"] == sub.active_agent and demo.attrs["material"] == trial.material
            obs = demo["obs"]
            assert obs["agent1_image"].shape == (5, 48, 64, 3) and obs["agent1_image"].dtype == np.uint8
            for frame in (0, 4):
                one, two = sub.load_images(frame)
                assert np.array_equal(obs["agent1_image"][frame], one)
                assert np.array_equal(obs["agent2_image"][frame], two)
            assert np.array_equal(demo["actions"], [r.commanded_opening_mm for r in sub.frames])
            assert np.array_equal(obs["measured_opening_mm"], [r.measured_opening_mm for r in sub.frames])
            assert np.array_equal(obs["sensor_timestamps_s"], [r.sensor_timestamps_s for r in sub.frames])
            assert np.array_equal(obs["current_ma"], [r.current_ma for r in sub.frames])
            assert np.array_equal(obs["slip"], np.asarray([r.slip for r in sub.frames], dtype=np.float32))
            assert np.array_equal(demo["target_mm"], sub.targets_mm)
            labels = json.loads(demo.attrs["labels_mm"])
            assert labels == ([None, None] if trial.material == "empty" else list(sub.labels_mm))
            assert demo["dones"][()].tolist() == [0, 0, 0, 0, 1] and not demo["rewards"][()].any()
        assert "commanded_opening_mm" not in data["demo_0/obs"]  # the action is not also an observation


def test_robomimic_masks_split_whole_trials(root: Path, tmp_path: Path) -> None:
    export_robomimic(root, tmp_path / "rm.hdf5", valid_fraction=0.4, seed=5)
    with h5py.File(tmp_path / "rm.hdf5", "r") as h5:
        train = [n.decode() for n in h5["mask/train"][()]]
        valid = [n.decode() for n in h5["mask/valid"][()]]
        trial_of = {name: h5["data"][name].attrs["trial"] for name in h5["data"]}
    assert sorted(train + valid) == sorted(trial_of) and not set(train) & set(valid)
    assert len({trial_of[n] for n in valid}) == 2  # round(0.4 × 5 trials)
    assert not {trial_of[n] for n in train} & {trial_of[n] for n in valid}


def test_split_by_trial_is_seeded_per_material_and_never_empty_or_total() -> None:
    material_of = {f"trial_{i:03d}": ("wood" if i <= 6 else "foam") for i in range(1, 11)} | {"trial_011": "gel"}
    split = split_by_trial(material_of, seed=1, val_fraction=0.2)
    assert len(split.val_trials) == 2 and split.unvalidated == ("gel",)  # one of 6 wood, one of 4 foam
    assert {material_of[t] for t in split.val_trials} == {"wood", "foam"}
    assert set(split.train_trials) | set(split.val_trials) == set(material_of)
    assert not set(split.train_trials) & set(split.val_trials)
    assert split_by_trial(material_of, seed=1, val_fraction=0.2) == split
    assert len({split_by_trial(material_of, seed=s, val_fraction=0.2).val_trials for s in range(8)}) > 1
    two = {"trial_001": "wood", "trial_002": "wood"}
    assert len(split_by_trial(two, seed=0, val_fraction=0.01).val_trials) == 1  # at least one of two
    assert len(split_by_trial(two, seed=0, val_fraction=0.9).train_trials) == 1  # never all of them
    assert split_by_trial(material_of, seed=0, val_fraction=0.0).val_trials == ()  # 0 asks for no validation
    held = split_by_trial(material_of, seed=0, val_fraction=0.2, val_material="foam")
    assert {material_of[t] for t in held.val_trials} == {"foam"} and "foam" not in {material_of[t] for t in
                                                                                     held.train_trials}


@pytest.mark.parametrize(
    ("material_of", "kwargs", "message"),
    [
        ({"a": "wood", "b": "wood"}, {"val_fraction": 1.0}, "the validation fraction must lie in 0..1"),
        ({"a": "wood", "b": "wood"}, {"val_fraction": -0.1}, "the validation fraction must lie in 0..1"),
        ({"a": "wood", "b": "wood"}, {"val_fraction": float("nan")}, "the validation fraction must lie in 0..1"),
        ({"a": "wood", "b": "foam"}, {"val_fraction": 0.5}, "none of a material with two or more"),
        ({"a": "wood"}, {"val_material": "gel"}, "validation material 'gel' is not in the data"),
        ({"a": "wood"}, {"val_material": "wood"}, "leaves no trial to train on"),
    ],
)
def test_split_by_trial_refuses_what_cannot_be_had(material_of: dict, kwargs: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        split_by_trial(material_of, seed=0, **{"val_fraction": 0.2, **kwargs})


def test_the_export_validates_the_trials_training_would(root: Path, tmp_path: Path) -> None:
    """The one rule: the same dataset and seed give the same validation trials to the export and to training."""
    written = export_robomimic(root, tmp_path / "rm.hdf5", valid_fraction=0.4, seed=5)
    material_of = {t.name: t.material for t, _ in _complete_sub_trials(root)}
    assert written.split is not None
    assert written.split[2] == split_by_trial(material_of, seed=5, val_fraction=0.4).val_trials


def test_nominal_fps_is_the_recorded_sensor_rate_else_the_minis(root: Path) -> None:
    assert nominal_fps(open_dataset(root)) == 25  # the builder's rig records no rate: the Mini's 25 fps
    meta = json.loads((root / "dataset.json").read_text())
    for agent in meta["rig"]["agents"]:
        agent["sensor"]["fps"] = 30.0
    (root / "dataset.json").write_text(json.dumps(meta))
    assert nominal_fps(open_dataset(root)) == 30


def test_export_refuses_a_dataset_with_problems_and_writes_nothing(root: Path, tmp_path: Path) -> None:
    next((root / "trial_004").glob("sub_3_*/2_*_f02.png")).write_bytes(b"not a png")
    with pytest.raises(DataError, match=r"1 validation problem\(s\), first: trial_004/sub_3_"):
        export_robomimic(root, tmp_path / "rm.hdf5", valid_fraction=0.2, seed=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "small.toml"]


def test_staging_keeps_the_old_export_until_the_new_one_is_complete(tmp_path: Path) -> None:
    out = tmp_path / "export"
    out.mkdir()
    (out / "old.txt").write_text("weeks of work")
    with pytest.raises(RuntimeError, match="disk gone"), staged(out, force=True) as tmp:
        tmp.mkdir()
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("disk gone")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"] and (out / "old.txt").exists()
    with pytest.raises(DataError, match="appeared while this export was written; not replaced"), staged(out) as tmp:
        tmp.mkdir()  # unforced: what is at --out stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"] and (out / "old.txt").exists()
    with staged(out, force=True) as tmp:
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    with pytest.raises(DataError, match="the export wrote nothing"), staged(tmp_path / "nothing"):
        pass


def test_staging_puts_the_old_export_back_when_the_new_one_cannot_take_its_place(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import gripkit.export.staging as staging

    out = tmp_path / "export"
    out.mkdir()
    (out / "old.txt").write_text("weeks of work")
    real_replace, calls = staging.os.replace, []

    def second_rename_fails(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(staging.os, "replace", second_rename_fails)
    with pytest.raises(DataError, match="No space left"), staged(out, force=True) as tmp:
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
    assert (out / "old.txt").read_text() == "weeks of work"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]


def test_staging_restores_an_old_export_a_killed_run_had_moved_aside(tmp_path: Path) -> None:
    out = tmp_path / "export"
    aside = tmp_path / ".export.replaced"  # killed between its two renames: the old export sits aside
    aside.mkdir()
    (aside / "old.txt").write_text("weeks of work")
    with pytest.raises(DataError, match="already exists .an earlier export's, put back.; choose to replace it"), \
            staged(out) as tmp:
        tmp.mkdir()  # never reached: without force the export is refused before it writes
    assert (out / "old.txt").read_text() == "weeks of work" and not aside.exists()
    with staged(out, force=True) as tmp:  # replacing it is asked for: the new export takes its place
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
    assert (out / "new.txt").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["export"]


def test_output_folder_rules(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    (tmp_path / "folder").mkdir()
    with pytest.raises(UsageError, match="is a file, not a folder"):
        check_output_folder(tmp_path / "file", "--out", force=True)
    with pytest.raises(UsageError, match="already exists; choose to replace it"):
        check_output_folder(tmp_path / "folder", "--out", force=False)
    with pytest.raises(UsageError, match=r"folder .*/no does not exist \(gripkit does not create it\)"):
        check_output_folder(tmp_path / "no" / "x", "--out", force=False)
    check_output_folder(tmp_path / "folder", "--out", force=True)
    check_output_folder(tmp_path / "new", "--out", force=False)


def test_cli_export_writes_refuses_and_forces(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "rm.hdf5"
    result = gripkit("dataset", "export", root, "--format", "robomimic", "--out", out, "--seed", "2")
    assert result.returncode == 0, result.stderr
    # one of the two wood trials and one of the two foam trials validate (4 sub-trials each); `empty` has one trial
    assert result.stdout == f"exported 17 episodes (85 frames, 9 train / 8 valid) of {root} as robomimic into {out}\n"
    before = out.read_bytes()
    again = gripkit("dataset", "export", root, "--format", "robomimic", "--out", out)
    assert again.returncode == 2 and again.stdout == ""
    assert again.stderr == f"gripkit: error: --out {out} already exists; pass --force to overwrite it\n"
    assert out.read_bytes() == before
    forced = gripkit("dataset", "export", root, "-f", "robomimic", "-o", out, "--force", "--valid-fraction", "0",
                     "--json")
    assert forced.returncode == 0, forced.stderr
    assert "--valid-fraction is now --val-fraction" in forced.stderr  # the old name still works, and says so
    assert json.loads(forced.stdout) == {"format": "robomimic", "out": str(out), "episodes": 17, "frames": 85,
                                         "train": 17, "valid": 0, "valid_trials": []}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "rm.hdf5", "small.toml"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--format", "robomimic", "--out", "{tmp}/x.hdf5", "--val-fraction", "0.95"),
         "--val-fraction must be a number in 0..0.9, got 0.95"),
        (("--format", "robomimic", "--out", "{tmp}/x.hdf5", "--val-fraction", "nan"),
         "--val-fraction must be a number in 0..0.9, got nan"),
        (("--format", "robomimic", "--out", "{tmp}/x.hdf5", "--seed", "-1"),
         "--seed must be a whole number in 0..4294967295, got -1"),
        (("--format", "robomimic", "--out", "{tmp}/no/x.hdf5"),
         "--out {tmp}/no/x.hdf5: folder {tmp}/no does not exist (gripkit does not create it)"),
        (("--format", "robomimic", "--out", "{tmp}/ds/x.hdf5"),
         "{tmp}/ds/x.hdf5: write the export outside the dataset folder {tmp}/ds"),
        (("--format", "lerobot", "--out", "{tmp}/small.toml"), "--out {tmp}/small.toml is a file, not a folder"),
    ],
)
def test_cli_export_bad_input_is_one_line(root: Path, tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    result = gripkit("dataset", "export", root, *(a.format(tmp=tmp_path) for a in args))
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == f"gripkit: error: {message.format(tmp=tmp_path)}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "small.toml"]


def test_cli_export_stopped_by_ctrl_c_leaves_nothing(tmp_path: Path) -> None:
    import signal

    wood = tmp_path / "wood"
    main(["collect", "--sim", "--material", "wood", "--trials", "3", "--quiet", "--out", str(wood)])
    out = tmp_path / "wood.hdf5"
    partial = tmp_path / ".wood.hdf5.partial"
    process = subprocess.Popen(
        [sys.executable, "-m", "gripkit", "dataset", "export", str(wood), "--format", "robomimic", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120
    while not partial.exists():  # validation is over: the demos are being written
        assert process.poll() is None, f"ended before {partial.name} appeared: {process.communicate()}"
        assert time.monotonic() < deadline, f"{partial.name} never appeared"
        time.sleep(0.02)
    time.sleep(0.3)
    assert process.poll() is None, "the export ended before the signal: make the dataset larger"
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130 and stdout == ""
    assert stderr.splitlines() == [f"gripkit: error: export stopped by the user; nothing written at {out}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wood"]


def test_a_one_sensor_import_exports_one_image_and_one_value_per_agent(tree: Path, tmp_path: Path) -> None:  # noqa: F811
    from gripkit.collect.letac.importer import import_letac

    src = tree
    import_letac(src, tmp_path / "one")
    subs = _complete_sub_trials(tmp_path / "one")
    written = export_robomimic(tmp_path / "one", tmp_path / "one.hdf5", valid_fraction=0.0, seed=0)
    assert written.episodes == len(subs) and written.frames == sum(len(s.frames) for _, s in subs)
    with h5py.File(tmp_path / "one.hdf5", "r") as h5:
        demo = h5["data/demo_0"]
        assert sorted(k for k in demo["obs"] if k.endswith("_image")) == ["agent1_image"]
        assert demo["actions"].shape == (len(subs[0][1].frames), 1)
        assert np.isnan(demo["obs/sensor_timestamps_s"][()]).all()  # an import has no timestamps: NaN, not made up
        assert np.array_equal(demo["obs/agent1_image"][0], subs[0][1].load_images(0)[0])


def _robomimic_imports() -> bool:
    try:
        import robomimic.utils.dataset
        import robomimic.utils.obs_utils  # noqa: F401
    except Exception:  # noqa: BLE001 - robomimic is not a dependency of gripkit; it brings torch and more
        return False
    return True


@pytest.mark.skipif(not _robomimic_imports(), reason="robomimic is not installed here (not a gripkit dependency)")
def test_robomimic_reads_the_export_by_split(root: Path, tmp_path: Path) -> None:
    import robomimic.utils.obs_utils as obs_utils
    from robomimic.utils.dataset import SequenceDataset

    written = export_robomimic(root, tmp_path / "rm.hdf5", valid_fraction=0.4, seed=5)
    low_dim = ["measured_opening_mm", "velocity_mm_s", "current_ma", "slip"]
    images = ["agent1_image", "agent2_image"]
    obs_utils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": low_dim, "rgb": images}})
    counts = {}
    for split in ("train", "valid"):
        data = SequenceDataset(
            hdf5_path=str(tmp_path / "rm.hdf5"), obs_keys=(*low_dim, *images),
            dataset_keys=("actions", "rewards", "dones", "target_mm"), load_next_obs=False, seq_length=1,
            filter_by_attribute=split, hdf5_cache_mode=None,
        )
        item = data[0]
        assert item["obs"]["agent1_image"].shape == (1, 48, 64, 3) and item["actions"].shape == (1, 2)
        assert item["target_mm"].shape == (1, 2)
        counts[split] = (data.n_demos, len(data))
        data.close_and_delete_hdf5_handle()
    assert written.split is not None
    train, valid, _ = written.split
    assert counts == {"train": (train, 5 * train), "valid": (valid, 5 * valid)} and train > 0 and valid > 0


def test_export_never_replaces_a_folder_holding_the_dataset(root: Path, tmp_path: Path) -> None:
    """`--out ..` with --force would move the new export over the folder the dataset lives in, deleting it."""
    from gripkit.export.staging import check_outside

    for holder in (tmp_path, root.parent.parent):
        with pytest.raises(UsageError, match="holds the dataset folder"):
            check_outside(holder, root)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    result = gripkit("dataset", "export", root, "--format", "lerobot", "--out", tmp_path, "--force")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == (f"gripkit: error: {tmp_path} holds the dataset folder {root}: replacing it "
                             "would delete the dataset; write the export elsewhere\n")
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
